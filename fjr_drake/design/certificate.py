"""The certificate of a design: checks of (P, Q) independent of the solver (`verify`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fjr_drake.design.polytope import (
    Vertex,
    build_vertices,
    hji_matrix,
    state_matrices,
    unique_values,
)
from fjr_drake.design.spec import DesignSpec
from fjr_drake.errors import VerificationError

__all__ = ["Certificate", "adversarial_search", "hji_eigenvalues", "sample_states", "verify"]

# Symmetry tolerance on the solver's Q, relative to ||Q||.
_SYMMETRY_RTOL = 1e-12


@dataclass(frozen=True)
class Certificate:
    """What `verify` measured; each eigenvalue is certified <= tol."""

    max_vertex_eig: float  # largest eigenvalue over all vertex matrices (19)
    worst_sampled_eig: float  # largest eigenvalue of (9) over the sampled states
    worst_sampled_state: dict[str, float]  # where: q2 (rad), dq1, dq2 (rad/s), factors
    n_samples: int  # random states (the box corners are checked in addition)
    n_states: int  # all states checked
    seed: int
    tol: float
    lmi_margin: float
    q_floor: float
    q_min_eig: float
    p_min_eig: float
    p_max_eig: float
    # The adversarial check (`adversarial_search`): the largest eigenvalue of (9) a
    # local optimiser found over the box from `adversarial_starts` starting points,
    # and where. None when it was not run (designs stored before it existed).
    adversarial_eig: float | None = None
    adversarial_state: dict[str, float] | None = None
    adversarial_starts: int = 0

    @property
    def vertex_margin(self) -> float:
        return -self.max_vertex_eig

    @property
    def sampled_margin(self) -> float:
        return -self.worst_sampled_eig

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping) -> Certificate:
        return cls(**data)


def sample_states(spec: DesignSpec, n: int, seed: int) -> dict[str, np.ndarray]:
    """n uniform random states of the polytope, plus its physical corners.

    The corners: q2 at the ends of its range and at the multiples of pi/2
    inside it, every sign combination of dq_max, and the ends of the
    uncertainty ranges. Returns arrays q2 (N,), dq (N, 2), mass_factor (N,),
    stiffness_factor (N,).
    """
    rng = np.random.default_rng(seed)
    lo, hi = spec.q2_range
    v = np.asarray(spec.dq_max)
    q2 = rng.uniform(lo, hi, n)
    dq = rng.uniform(-1.0, 1.0, (n, 2)) * v
    f = rng.uniform(*spec.mass_range, n)
    k = rng.uniform(*spec.stiffness_range, n)
    special = [lo, hi] + [
        j * math.pi / 2 for j in range(math.ceil(lo / (math.pi / 2)), 1 + int(hi // (math.pi / 2)))
    ]
    corners = [
        (qq, s1 * v[0], s2 * v[1], ff, kk)
        for qq in unique_values(special)
        for s1 in (-1.0, 1.0)
        for s2 in (-1.0, 1.0)
        for ff in unique_values(spec.mass_range)
        for kk in unique_values(spec.stiffness_range)
    ]
    c = np.array(corners)
    return {
        "q2": np.concatenate([q2, c[:, 0]]),
        "dq": np.concatenate([dq, c[:, 1:3]]),
        "mass_factor": np.concatenate([f, c[:, 3]]),
        "stiffness_factor": np.concatenate([k, c[:, 4]]),
    }


def hji_eigenvalues(P, gamma, spec: DesignSpec, states: Mapping[str, np.ndarray]) -> np.ndarray:
    """Largest eigenvalue of (9) at each state of `states` (as from `sample_states`)."""
    M, C, K = state_matrices(
        states["q2"], states["dq"], spec.params, states["mass_factor"], states["stiffness_factor"]
    )
    X = hji_matrix(
        P,
        gamma,
        M,
        C,
        K,
        spec.H_matrix,
        spec.D_matrix,
        states["mass_factor"],
        states["stiffness_factor"],
    )
    return np.linalg.eigvalsh(X)[:, -1]


def _state_dict(x) -> dict[str, float]:
    q2, dq1, dq2, f, k = (float(v) for v in x)
    return {"q2": q2, "dq1": dq1, "dq2": dq2, "mass_factor": f, "stiffness_factor": k}


def adversarial_search(
    P, gamma: float, spec: DesignSpec, n_starts: int = 64, seed: int = 0, starts=None
) -> tuple[float, dict[str, float]]:
    """The largest eigenvalue of (9) a local optimiser finds over the box, and where.

    Random sampling checks (9) where the samples fall; the largest eigenvalue is a
    smooth function of the state (q2, dq1, dq2 and the uncertainty factors), so a
    gradient method climbs to its local maxima. L-BFGS-B, bounded by the box,
    starts from `n_starts` uniform random states (seeded) plus any `starts` given
    (e.g. the worst sampled states). A maximum inside a small region that
    the samples miss is found this way; the result is still a lower bound of the
    true maximum (a local method), which is why both checks are kept.
    """
    from scipy.optimize import minimize

    lo, hi = spec.q2_range
    v = np.asarray(spec.dq_max, float)
    box = np.array([(lo, hi), (-v[0], v[0]), (-v[1], v[1]), spec.mass_range, spec.stiffness_range])
    width = box[:, 1] - box[:, 0]

    def eigs(X: np.ndarray) -> np.ndarray:
        states = {
            "q2": X[:, 0],
            "dq": X[:, 1:3],
            "mass_factor": X[:, 3],
            "stiffness_factor": X[:, 4],
        }
        return hji_eigenvalues(P, gamma, spec, states)

    rng = np.random.default_rng(seed)
    X0 = rng.uniform(box[:, 0], box[:, 1], (n_starts, 5))
    if starts is not None and len(starts):
        X0 = np.vstack([X0, np.asarray(starts, float).reshape(-1, 5)])
    # L-BFGS-B from each start, bounded by the box; the value and its gradient (central
    # differences) come from one vectorised evaluation of 11 states.
    h = 1e-7 * np.maximum(width, 1e-12)
    shifts = np.vstack([np.zeros(5), np.diag(h), -np.diag(h)])

    def value_and_grad(x):
        e = eigs(x + shifts)
        grad = np.where(width > 0, (e[1:6] - e[6:11]) / (2 * h), 0.0)
        return -e[0], -grad

    best, best_x = -math.inf, X0[0]
    for x0 in X0:
        res = minimize(
            value_and_grad, x0, jac=True, method="L-BFGS-B", bounds=[tuple(b) for b in box]
        )
        for x in (res.x, x0):
            value = float(eigs(x[None, :])[0])
            if value > best:
                best, best_x = value, x
    return best, _state_dict(best_x)


def verify(
    P,
    Q,
    gamma: float,
    spec: DesignSpec,
    vertices: Sequence[Vertex] | None = None,
    *,
    n_samples: int | None = None,
    seed: int | None = None,
    tol: float | None = None,
) -> Certificate:
    """Check a design independently of the solver; raise VerificationError if it fails.

    1. Q and P = Q^-1 are symmetric positive definite (P is recomputed from Q).
    2. Every vertex matrix (19) has largest eigenvalue <= tol.
    3. At n_samples random states of the polytope, and at its corners, the
       original inequality (9), with A, B1, B2 evaluated at that state (and
       the uncertainty factors, if any), has largest eigenvalue <= tol.
    4. The adversarial check (`adversarial_search`, spec.adversarial_starts
       starting points plus the 8 worst sampled states): the largest eigenvalue
       of (9) a local optimiser finds in the box is <= tol.
    """
    n_samples = spec.n_samples if n_samples is None else int(n_samples)
    seed = spec.seed if seed is None else int(seed)
    tol = spec.tol if tol is None else float(tol)
    vertices = build_vertices(spec) if vertices is None else vertices
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    failures = []
    if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(P))):
        raise VerificationError("P or Q is not finite")
    for name, X in (("Q", Q), ("P", P)):
        if np.max(np.abs(X - X.T)) > _SYMMETRY_RTOL * np.max(np.abs(X)):
            failures.append(
                f"{name} is not symmetric: max |{name} - {name}^T| = {np.abs(X - X.T).max():.3g}"
            )
    if not np.allclose(P @ Q, np.eye(Q.shape[0]), rtol=0, atol=1e-9):
        failures.append("P is not the inverse of Q")
    eig_q = np.linalg.eigvalsh(0.5 * (Q + Q.T))
    eig_p = np.linalg.eigvalsh(0.5 * (P + P.T))
    if eig_p[0] <= 0 or eig_q[0] <= 0:
        failures.append(f"P is not positive definite: eigenvalues of P {eig_p}")
    mu = 1.0 / gamma**2
    H, D = spec.H_matrix, spec.D_matrix
    vertex_eigs = [float(np.linalg.eigvalsh(v.matrix(Q, mu, H, D))[-1]) for v in vertices]
    max_vertex = max(vertex_eigs)
    if max_vertex > tol:
        i = int(np.argmax(vertex_eigs))
        failures.append(
            f"vertex LMI (19) violated: largest eigenvalue {max_vertex:.3g} > tol {tol:g} "
            f"at vertex {i} {vertices[i].to_dict()}"
        )
    states = sample_states(spec, n_samples, seed)
    eigs = hji_eigenvalues(P, gamma, spec, states)
    j = int(np.argmax(eigs))
    worst_state = {
        "q2": float(states["q2"][j]),
        "dq1": float(states["dq"][j, 0]),
        "dq2": float(states["dq"][j, 1]),
        "mass_factor": float(states["mass_factor"][j]),
        "stiffness_factor": float(states["stiffness_factor"][j]),
    }
    if not np.all(np.isfinite(eigs)):
        failures.append("inequality (9) is not finite at some sampled state")
    elif eigs[j] > tol:
        failures.append(
            f"inequality (9) violated at a sampled state {worst_state}: "
            f"largest eigenvalue {eigs[j]:.3g} > tol {tol:g}"
        )
    adversarial, adversarial_state = None, None
    if spec.adversarial_starts > 0 and np.all(np.isfinite(eigs)):
        worst = np.argsort(eigs)[-8:]
        starts = [
            (
                states["q2"][i],
                *states["dq"][i],
                states["mass_factor"][i],
                states["stiffness_factor"][i],
            )
            for i in worst
        ]
        adversarial, adversarial_state = adversarial_search(
            P, gamma, spec, spec.adversarial_starts, seed, starts
        )
        if adversarial > tol:
            failures.append(
                f"inequality (9) violated at {adversarial_state}, found by the adversarial "
                f"check: largest eigenvalue {adversarial:.3g} > tol {tol:g}"
            )
    if failures:
        raise VerificationError("design rejected: " + "; ".join(failures))
    return Certificate(
        max_vertex_eig=max_vertex,
        worst_sampled_eig=float(eigs[j]),
        worst_sampled_state=worst_state,
        n_samples=n_samples,
        n_states=int(eigs.size),
        seed=seed,
        tol=tol,
        lmi_margin=spec.lmi_margin,
        q_floor=spec.q_floor,
        q_min_eig=float(eig_q[0]),
        p_min_eig=float(eig_p[0]),
        p_max_eig=float(eig_p[-1]),
        adversarial_eig=adversarial,
        adversarial_state=adversarial_state,
        adversarial_starts=spec.adversarial_starts if adversarial is not None else 0,
    )
