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
    vertex_matrix,
)
from fjr_drake.design.spec import DesignSpec
from fjr_drake.errors import VerificationError

__all__ = ["Certificate", "hji_eigenvalues", "sample_states", "verify"]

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
    X = hji_matrix(P, gamma, M, C, K, spec.H_matrix, spec.D_matrix)
    return np.linalg.eigvalsh(X)[:, -1]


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
    vertex_eigs = [
        float(np.linalg.eigvalsh(vertex_matrix(Q, mu, v.M, v.C, v.K, H, D))[-1]) for v in vertices
    ]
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
    )
