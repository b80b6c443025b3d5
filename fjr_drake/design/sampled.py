"""The H-infinity design for an arm of n joints: the LMIs imposed at sampled states.

For the paper's planar arm, (9) is made multi-affine in cos q2, h dq1 and h dq2, and its 8
vertex LMIs (19) hold on the whole box (`design.polytope`): a proof. For n joints M^-1 is a
rational function of n - 1 angles and no such vertex set exists. Here the same inequality,
in the form (19) (multiplied by M Q on both sides, Q = P^-1, and a Schur complement),

    [[-C Q M^T - M Q C^T + rho K (D^T D)^-1 K + I / gamma^2, M Q H^T], [H Q M^T, -I]] <= -margin I,

is imposed with one constant Q at a finite set of states (q, dq, mass factor, stiffness
factor) of the box, and the result is checked afterwards by (9) itself with P = Q^-1 at
10,000 fresh random states and by an adversarial search for the worst state: a sampled
certificate, evidence and not a proof, and reported as such.

The states are chosen by constraint generation: a first set (random angles, speeds at the
corners of the speed box, since for fixed q the inequality is affine in dq and its largest
eigenvalue is convex in dq, so its maximum over the speed box is at a corner), then, round
after round, the states where the solved design violates (9) most (among fresh random
states and the ends of an ascent from the worst ones) are added, until a round finds none.

Numerics that do not depend on the arm's units. The SDP is solved for the arm scaled by
its inertia m0 (the largest eigenvalue of M at the nominal pose): M/m0, C/m0, K/m0, H/m0,
D/m0; then Q_scaled = m0^2 Q, and (9) is m0^2 times (9) of the scaled arm. An arm whose
masses, inertias, stiffnesses (and weights) are all multiplied by one factor has the same
scaled SDP, hence the same P / m0^2 and the same u_r = -(D^T D)^-1 B2^T P s. The margins
and floors below are in the scaled units, and the certificate's eigenvalues are reported
in them (those of (9) divided by m0^2).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from fjr_drake.design.polytope import hji_matrix, mismatch_factor
from fjr_drake.design.sdp import solver_options, solver_status
from fjr_drake.errors import InfeasibleDesign, SolverStatusError, VerificationError
from fjr_drake.model import rigid_body
from fjr_drake.model.chain import ChainParams

__all__ = [
    "SAMPLED_FORMAT",
    "SampledDesign",
    "SampledSpec",
    "chain_state_matrices",
    "solve_sampled_design",
    "speed_corners",
    "static_gain",
]

SAMPLED_FORMAT = "fjr_drake.sampled_design/1"
#: A state stays in the next round's SDP while its block is within this of binding (scaled
#: units; the blocks are of order one): the states far inside are left out, and come back
#: from the pool if an answer violates them.
ACTIVE_SLACK = 0.05
#: The solvers tried, in order, when one stops short of "solved".
SOLVER_ORDER = ("clarabel", "scs", "csdp")


@dataclass(frozen=True, eq=False)
class SampledSpec:
    """What defines a sampled design (every length in rad, rad/s; weights per module doc)."""

    params: ChainParams
    # H = [diag(h); 0] and D = [0; diag(d)] (z = [h_i s_i; d_i u_i]): the state weight
    # (unit of z per rad/s of s) and the input weight (unit of z per rad of motor angle), one
    # per joint or one for all
    h: np.ndarray | float
    d: np.ndarray | float
    gamma: float | None = None  # None: gamma_factor x the smallest feasible gamma
    gamma_factor: float = 2.0
    q_range: np.ndarray | None = None  # (n, 2) rad; None: [-pi, pi] for every joint
    dq_max: np.ndarray | None = None  # (n,) rad/s
    mass_range: tuple[float, float] = (1.0, 1.0)
    stiffness_range: tuple[float, float] = (1.0, 1.0)
    nominal_q: np.ndarray | None = None  # the pose where the gain is reported and m0 is taken
    # The rule picks the Q of the largest t with Q >= t W (scaled units), W = q_weight (an
    # n x n positive definite matrix, or n numbers: its diagonal): with W = I the largest
    # lambda_min(Q), the paper's rule; a W shaped like the arm's natural Q (the decoupled
    # design's, `sim.chain_arm`) does not ask every direction of s for the same Q
    # (None: I).
    q_weight: np.ndarray | None = None
    solver: str = "clarabel"  # the first of SOLVER_ORDER to try
    q_floor: float = 1e-6  # scaled Q >= q_floor I
    # Every imposed block <= -lmi_margin I (scaled units, where rho K (D^T D)^-1 K is of
    # order one by the d rule). Larger than the vertex design's 1e-6: a design that holds
    # at the sampled states only by a hair is violated next to them, and constraint
    # generation then needs many rounds; 1 % of the blocks' scale keeps the states between
    # the samples inside (measured on the Panda: tests/design/test_sampled.py).
    lmi_margin: float = 1e-2
    n_initial: int = 0  # states of the first round (0: 24 n)
    n_check: int = 2000  # fresh random states per round
    max_rounds: int = 20
    n_samples: int = 10_000  # the certificate's random states
    adversarial_starts: int = 16
    seed: int = 0
    tol: float = 1e-9  # the certificate's eigenvalues must be <= tol (scaled units)

    def __post_init__(self) -> None:
        n = self.params.n
        set_ = object.__setattr__
        q_range = np.tile([-math.pi, math.pi], (n, 1)) if self.q_range is None else self.q_range
        set_(self, "q_range", np.asarray(q_range, float).reshape(n, 2))
        if self.dq_max is None:
            raise ValueError("SampledSpec.dq_max (rad/s, one per joint) is required")
        set_(self, "dq_max", np.asarray(self.dq_max, float).reshape(n))
        nominal = np.zeros(n) if self.nominal_q is None else self.nominal_q
        set_(self, "nominal_q", np.asarray(nominal, float).reshape(n))
        weight = np.ones(n) if self.q_weight is None else np.asarray(self.q_weight, float)
        weight = np.diag(weight) if weight.ndim == 1 else weight
        if (
            weight.shape != (n, n)
            or not np.all(np.isfinite(weight))
            or np.max(np.abs(weight - weight.T)) > 1e-12 * np.max(np.abs(weight))
            or np.min(np.linalg.eigvalsh(weight)) <= 0
        ):
            raise ValueError(f"SampledSpec.q_weight must be positive definite, got {weight!r}")
        set_(self, "q_weight", weight)
        h = np.asarray(self.h, float)
        if h.ndim == 2:  # the whole first block of H (n x n, full column rank)
            if h.shape != (n, n) or not np.all(np.isfinite(h)) or np.linalg.matrix_rank(h) < n:
                raise ValueError(f"design.h must be n values or an invertible n x n, got {h!r}")
            set_(self, "h", h)
        for name in ("d",) if h.ndim == 2 else ("h", "d"):
            v = np.broadcast_to(np.asarray(getattr(self, name), float), (n,)).copy()
            if not (np.all(np.isfinite(v)) and np.all(v > 0.0)):
                raise ValueError(f"design.{name} must be > 0, got {v!r}")
            v.setflags(write=False)
            set_(self, name, v)
        if self.gamma is not None and not (math.isfinite(self.gamma) and self.gamma > 0):
            raise ValueError(f"design.gamma must be > 0, got {self.gamma!r}")
        if np.any(self.dq_max < 0) or not np.all(np.isfinite(self.dq_max)):
            raise ValueError(f"design.speed_bound must be finite and >= 0, got {self.dq_max}")
        if self.solver not in SOLVER_ORDER:
            raise ValueError(f"design.solver must be one of {SOLVER_ORDER}, got {self.solver!r}")

    @property
    def n(self) -> int:
        return self.params.n

    @property
    def H(self) -> np.ndarray:
        n = self.n
        top = self.h if self.h.ndim == 2 else np.diag(self.h)
        return np.vstack([top, np.zeros((n, n))])

    @property
    def D(self) -> np.ndarray:
        n = self.n
        return np.vstack([np.zeros((n, n)), np.diag(self.d)])

    def inertia_scale(self) -> float:
        """m0: the largest eigenvalue of M at the nominal pose (kg m^2)."""
        M = np.asarray(rigid_body.mass_matrix(self.nominal_q, self.params), float)
        return float(np.max(np.linalg.eigvalsh(M)))

    def key(self) -> dict:
        """Everything the design depends on, as plain data (for caches)."""
        return {
            "params": [self.params.structure.key(), self.params.to_vector()],
            "h": self.h.tolist(), "d": self.d.tolist(), "gamma": self.gamma,
            "gamma_factor": self.gamma_factor,
            "q_range": self.q_range.tolist(), "dq_max": self.dq_max.tolist(),
            "mass_range": list(self.mass_range), "stiffness_range": list(self.stiffness_range),
            "nominal_q": self.nominal_q.tolist(), "q_weight": self.q_weight.tolist(),
            "solver": self.solver,
            "q_floor": self.q_floor, "lmi_margin": self.lmi_margin, "n_initial": self.n_initial,
            "n_check": self.n_check, "max_rounds": self.max_rounds,
            "n_samples": self.n_samples, "adversarial_starts": self.adversarial_starts,
            "seed": self.seed, "tol": self.tol,
        }  # fmt: skip


# --------------------------------------------------------------------------- #
# The model's matrices at a batch of states
# --------------------------------------------------------------------------- #


def chain_state_matrices(q, dq, params: ChainParams, mass_factor=1.0, stiffness_factor=1.0):
    """Stacks (N, n, n) of M(q), C(q, dq) and K at N states (q, dq: (N, n)), the true
    plant's: M and C scale with the mass factor, K with the stiffness factor."""
    q = np.atleast_2d(np.asarray(q, float))
    dq = np.atleast_2d(np.asarray(dq, float))
    N = q.shape[0]
    M = _mass_batch(q, params)
    C = _coriolis_batch(q, dq, params)
    f = np.broadcast_to(np.asarray(mass_factor, float), (N,))[:, None, None]
    k = np.broadcast_to(np.asarray(stiffness_factor, float), (N,))[:, None, None]
    K = k * np.diag(np.asarray(params.stiffness, float))[None]
    return M * f, C * f, K


def _mass_batch(q, params: ChainParams) -> np.ndarray:
    """(N, n, n): M at N poses (one batched pass)."""
    N, n = q.shape
    return np.moveaxis(
        np.asarray(rigid_body.mass_matrix(q.T, params), float).reshape(n, n, N), -1, 0
    )


def _coriolis_batch(q, dq, params: ChainParams) -> np.ndarray:
    """(N, n, n): C(q, dq) at N states, all its columns C e_j in one batched Newton-Euler
    pass over the N n states (so the Python overhead of the pass is paid once)."""
    N, n = q.shape
    qs = np.repeat(q, n, axis=0).T  # state i, column j at i n + j
    dqs = np.repeat(dq, n, axis=0).T
    e = np.tile(np.eye(n), (N, 1)).T
    cols = np.asarray(rigid_body.inverse_dynamics(qs, dqs, e, None, params, gravity=False), float)
    return np.moveaxis(cols.reshape(n, N, n), 0, 1)  # [i, row, column]


def _christoffel_batch(q, params: ChainParams) -> np.ndarray:
    """(N, n, n, n): G[:, k] = C(q, e_k) at N poses, from the n (n + 1) / 2 products
    C(q, e_k) e_j = C(q, e_j) e_k (the Christoffel symmetry), in one batched pass."""
    N, n = q.shape
    pairs = [(k, j) for k in range(n) for j in range(k, n)]
    qs = np.repeat(q, len(pairs), axis=0).T
    u = np.tile(np.array([np.eye(n)[k] for k, _ in pairs]), (N, 1)).T
    v = np.tile(np.array([np.eye(n)[j] for _, j in pairs]), (N, 1)).T
    out = np.asarray(rigid_body.inverse_dynamics(qs, u, v, None, params, gravity=False), float)
    out = out.reshape(n, N, len(pairs))
    G = np.empty((N, n, n, n))
    for c, (k, j) in enumerate(pairs):
        G[:, k, :, j] = out[:, :, c].T
        G[:, j, :, k] = out[:, :, c].T
    return G


@dataclass
class _States:
    q: np.ndarray  # (N, n)
    dq: np.ndarray  # (N, n)
    f: np.ndarray  # (N,)
    k: np.ndarray  # (N,)

    def __len__(self) -> int:
        return self.q.shape[0]

    def extend(self, other: _States) -> None:
        self.q = np.vstack([self.q, other.q])
        self.dq = np.vstack([self.dq, other.dq])
        self.f = np.concatenate([self.f, other.f])
        self.k = np.concatenate([self.k, other.k])

    def take(self, index) -> _States:
        return _States(self.q[index], self.dq[index], self.f[index], self.k[index])

    def to_dict(self, i: int) -> dict:
        return {
            "q": self.q[i].tolist(),
            "dq": self.dq[i].tolist(),
            "mass_factor": float(self.f[i]),
            "stiffness_factor": float(self.k[i]),
        }


def _random_states(spec: SampledSpec, N: int, rng, corners: float = 1.0) -> _States:
    """N states: q uniform in the box; dq at a random corner of the speed box (a fraction
    `corners` of them) or uniform inside it; the factors at the ends of their ranges or
    inside."""
    n = spec.n
    lo, hi = spec.q_range[:, 0], spec.q_range[:, 1]
    q = rng.uniform(lo, hi, (N, n))
    signs = rng.choice([-1.0, 1.0], (N, n))
    inside = rng.uniform(-1.0, 1.0, (N, n))
    use_corner = rng.uniform(size=N) < corners
    dq = np.where(use_corner[:, None], signs, inside) * spec.dq_max
    f = rng.choice(spec.mass_range, N) if N else np.zeros(0)
    k = rng.choice(spec.stiffness_range, N) if N else np.zeros(0)
    return _States(q, dq, np.asarray(f, float), np.asarray(k, float))


# --------------------------------------------------------------------------- #
# The SDP
# --------------------------------------------------------------------------- #


def _basis(n: int) -> list[np.ndarray]:
    out = []
    for a in range(n):
        for b in range(a, n):
            E = np.zeros((n, n))
            E[a, b] = E[b, a] = 1.0
            out.append(E)
    return out


def _lmi_data(spec: SampledSpec, states: _States, scale: float):
    """Per state, the matrices of F(x) = -(block + margin I) = F0 + sum_i x_i F_i >= 0 for the
    scaled Q's entries x (the symmetric basis), and F_mu (the coefficient of mu = 1/gamma^2)."""
    n = spec.n
    M, C, K = chain_state_matrices(states.q, states.dq, spec.params, states.f, states.k)
    M, C, K = M / scale, C / scale, K / scale
    # H enters (19) only as H^T H (H^T D = 0): its n x n Cholesky factor gives the same LMI
    # with a block of 2 n rows instead of n + p
    H = np.linalg.cholesky(spec.H.T @ spec.H).T / scale
    D = spec.D / scale
    p = H.shape[0]
    R_inv = np.linalg.inv(D.T @ D)
    rho = np.array([mismatch_factor(f, k) for f, k in zip(states.f, states.k, strict=True)])
    krk = rho[:, None, None] * (K @ R_inv @ np.swapaxes(K, -1, -2))
    N = len(states)
    size = n + p
    F0 = np.zeros((N, size, size))
    F0[:, :n, :n] = -krk - spec.lmi_margin * np.eye(n)
    F0[:, n:, n:] = (1.0 - spec.lmi_margin) * np.eye(p)
    Fi = []
    for E in _basis(n):
        F = np.zeros((N, size, size))
        cross = C @ E @ np.swapaxes(M, -1, -2)
        F[:, :n, :n] = cross + np.swapaxes(cross, -1, -2)
        MQH = M @ E @ H.T
        F[:, :n, n:] = -MQH
        F[:, n:, :n] = -np.swapaxes(MQH, -1, -2)
        Fi.append(F)
    F_mu = np.zeros((N, size, size))
    F_mu[:, :n, :n] = -np.eye(n)
    return F0, Fi, F_mu


@dataclass
class _Solved:
    outcome: str  # "solved", "infeasible", "failed"
    status: str
    Q: np.ndarray | None = None
    mu: float | None = None
    seconds: float = 0.0
    solver: str = ""


def _solve(spec: SampledSpec, data, mu: float | None, solver_name: str) -> _Solved:
    """maximize t (Q >= t I) at fixed mu, or maximize mu (mu None), over the states' LMIs."""
    from pydrake.solvers import MathematicalProgram, SolutionResult

    F0, Fi, F_mu = data
    n = spec.n
    basis = _basis(n)
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(len(basis), "q")
    extra = prog.NewContinuousVariables(1, "t" if mu is not None else "mu")
    variables = np.concatenate([x, extra])
    for k in range(F0.shape[0]):
        f0 = F0[k] + (
            -mu * np.eye(F0.shape[1]) * _top_left(F0.shape[1], n) if mu is not None else 0
        )
        mats = [f0] + [F[k] for F in Fi]
        if mu is None:
            prog.AddLinearMatrixInequalityConstraint([*mats, F_mu[k]], variables)
        else:
            prog.AddLinearMatrixInequalityConstraint(mats, x)
    floor = [-spec.q_floor * np.eye(n), *basis]
    prog.AddLinearMatrixInequalityConstraint(floor, x)
    if mu is not None:  # Q - t I >= 0, maximise t
        weight = -spec.q_weight
        prog.AddLinearMatrixInequalityConstraint([np.zeros((n, n)), *basis, weight], variables)
    else:
        prog.AddBoundingBoxConstraint(0.0, np.inf, extra[0])
    prog.AddLinearCost(-extra[0])
    try:
        solver, options = solver_options(solver_name)
    except SolverStatusError:
        return _Solved("failed", f"{solver_name} is not available", solver=solver_name)
    start = time.perf_counter()
    result = solver.Solve(prog, None, options)
    seconds = time.perf_counter() - start
    code = result.get_solution_result()
    status, native_ok = solver_status(result, solver_name)
    if code == SolutionResult.kSolutionFound:
        values = result.GetSolution(variables)
        Q = sum(v * E for v, E in zip(values[:-1], basis, strict=True))
        out = _Solved("solved" if native_ok else "almost", status, Q, None, seconds, solver_name)
        out.mu = float(values[-1]) if mu is None else mu
        return out
    if code in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
        return _Solved("infeasible", status, seconds=seconds, solver=solver_name)
    return _Solved("failed", status, seconds=seconds, solver=solver_name)


def _top_left(size: int, n: int) -> np.ndarray:
    out = np.zeros((size, size))
    out[:n, :n] = 1.0
    return out


def _solve_with_fallback(spec, data, mu, check) -> _Solved:
    """The first solver of SOLVER_ORDER (from spec.solver on) whose answer is "solved", or
    "almost solved" and accepted by `check` (the states' inequality at the answer)."""
    order = list(SOLVER_ORDER)
    order = order[order.index(spec.solver) :] + order[: order.index(spec.solver)]
    tried = []
    for name in order:
        r = _solve(spec, data, mu, name)
        tried.append(f"{name}: {r.status}")
        if r.outcome == "solved" or (r.outcome == "almost" and check(r)):
            r.status = "; ".join(tried)
            return r
        if r.outcome == "infeasible":
            r.status = "; ".join(tried)
            return r
    return _Solved("failed", "; ".join(tried))


def _block_worst(data, Q, mu) -> float:
    """The largest eigenvalue of the imposed blocks at the answer (<= -margin when they hold)."""
    F0, Fi, F_mu = data
    n = Q.shape[0]
    x = [Q[a, b] for a in range(n) for b in range(a, n)]
    F = F0 + sum(v * Fm for v, Fm in zip(x, Fi, strict=True)) + mu * F_mu
    return float(-np.min(np.linalg.eigvalsh(F)))


# --------------------------------------------------------------------------- #
# (9) at states, and the search for the worst one
# --------------------------------------------------------------------------- #


def _scaled_model(spec: SampledSpec, q, f, scale):
    """M / m0, M^-1 m0 and the Christoffel slices G_k = C(q, e_k) / m0 at poses q (N, n)."""
    q = np.atleast_2d(np.asarray(q, float))
    M = _mass_batch(q, spec.params) * (f[:, None, None] / scale)
    G = _christoffel_batch(q, spec.params) * (f[:, None, None, None] / scale)
    return M, np.linalg.inv(M), G


def _constant_part(spec: SampledSpec, P, gamma, M_inv, f, k, scale):
    """The terms of (9) that do not depend on dq, at each pose (scaled units)."""
    H, D = spec.H / scale, spec.D / scale
    R_inv = np.linalg.inv(D.T @ D)
    K = np.diag(np.asarray(spec.params.stiffness, float)) / scale
    B2 = M_inv @ (k[:, None, None] * K[None])
    PB1 = -P @ M_inv
    PB2 = P @ B2
    rho = np.array([mismatch_factor(a, b) for a, b in zip(f, k, strict=True)])[:, None, None]
    return (
        PB1 @ np.swapaxes(PB1, -1, -2) / gamma**2
        + (H.T @ H)[None]
        + rho * (PB2 @ R_inv @ np.swapaxes(PB2, -1, -2))
    )


def speed_corners(spec: SampledSpec) -> np.ndarray:
    """(2^n, n): the corners of the speed box (for fixed q, (9) is affine in dq, so its
    largest eigenvalue over the box is largest at one of them)."""
    n = spec.n
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * n, indexing="ij")).reshape(n, -1).T
    return signs * spec.dq_max


def _hji_corners(spec, P, gamma, q, f, k, scale, corners, chunk: int = 256) -> np.ndarray:
    """(N, V): the largest eigenvalue of (9) / m0^2 at each pose q[i] with the speeds of
    each corner (the factors f[i], k[i])."""
    out = np.empty((q.shape[0], corners.shape[0]))
    for s in range(0, q.shape[0], chunk):
        sl = slice(s, s + chunk)
        _, M_inv, G = _scaled_model(spec, q[sl], f[sl], scale)
        const = _constant_part(spec, P, gamma, M_inv, f[sl], k[sl], scale)
        C = np.einsum("nkij,vk->nvij", G, corners)
        PA = -P @ (M_inv[:, None] @ C)
        X = PA + np.swapaxes(PA, -1, -2) + const[:, None]
        out[sl] = np.linalg.eigvalsh(X)[..., -1]
    return out


def _hji_states(spec, P, gamma, q, dq, f, k, scale) -> np.ndarray:
    """(N,): the largest eigenvalue of (9) / m0^2 at states (q[i], dq[i], f[i], k[i])."""
    M, C, K = chain_state_matrices(q, dq, spec.params, f, k)
    X = hji_matrix(P, gamma, M / scale, C / scale, K / scale, spec.H / scale, spec.D / scale, f, k)
    return np.linalg.eigvalsh(X)[:, -1]


def _ascent(spec, P, gamma, q, dq, f, k, scale, iters: int = 30) -> np.ndarray:
    """Projected gradient ascent in q of (9)'s largest eigenvalue from every start at once
    (each with its speeds held; central differences, one batch per step); the poses."""
    q = np.array(q, float)
    S, n = q.shape
    lo, hi = spec.q_range[:, 0], spec.q_range[:, 1]
    width = np.maximum(hi - lo, 1e-12)
    step = 0.05 * width
    h = 1e-6 * width
    rep = 2 * n + 1
    dqr, fr, kr = np.repeat(dq, rep, axis=0), np.repeat(f, rep), np.repeat(k, rep)
    for _ in range(iters):
        here = q[:, None, :]
        probes = np.concatenate([here, here + np.diag(h), here - np.diag(h)], axis=1)
        e = _hji_states(spec, P, gamma, probes.reshape(-1, n), dqr, fr, kr, scale)
        e = e.reshape(S, rep)
        grad = (e[:, 1 : n + 1] - e[:, n + 1 :]) / (2 * h)
        direction = grad * width
        norm = np.linalg.norm(direction / width, axis=1, keepdims=True)
        q = np.clip(q + step * direction / np.maximum(norm, 1e-300), lo, hi)
        step = 0.85 * step
    return q


def _random_poses(spec: SampledSpec, N: int, rng):
    """N poses uniform in the box, with mass factors at the ends of their range and the
    stiffness factor at its smallest (the worst of (19)'s mismatch term, `build_vertices`)."""
    lo, hi = spec.q_range[:, 0], spec.q_range[:, 1]
    q = rng.uniform(lo, hi, (N, spec.n))
    f = rng.choice(np.asarray(spec.mass_range, float), N)
    k = np.full(N, float(spec.stiffness_range[0]))
    return q, f, k


def _violators(values: np.ndarray, threshold: float, per_pose: int):
    """(pose index, corner index) of the largest values above `threshold`, at most
    `per_pose` corners per pose."""
    out = []
    order = np.argsort(-values, axis=1)[:, :per_pose]
    for i in range(values.shape[0]):
        for v in order[i]:
            if values[i, v] > threshold:
                out.append((i, int(v)))
    return out


# --------------------------------------------------------------------------- #
# The result
# --------------------------------------------------------------------------- #


@dataclass(frozen=True, eq=False)
class SampledDesign:
    """A design by sampled LMIs, with its sampled certificate (module docstring)."""

    spec: SampledSpec
    P: np.ndarray  # the storage function E = s^T P s (physical units)
    Q: np.ndarray  # P^-1
    gamma: float
    gamma_min: float  # the smallest gamma feasible at the design states
    scale: float  # m0, kg m^2
    states: int  # design states after the last round
    rounds: int
    solver: str
    solver_status: str
    solve_time: float  # s
    seconds: float  # s, the whole design with its certificate
    worst_sampled: float  # largest eigenvalue of (9) / m0^2 at the certificate's states
    worst_state: dict
    adversarial: float  # the worst the ascent found
    adversarial_state: dict
    n_certificate: int
    gain: np.ndarray  # (D^T D)^-1 K M(q_nom)^-1 P, rad per rad/s of s
    gain_norm_max: float  # over the certificate's poses
    record: dict = field(default_factory=dict)
    kind: str = "sampled"

    @property
    def H(self) -> np.ndarray:
        return self.spec.H

    @property
    def D(self) -> np.ndarray:
        return self.spec.D

    @property
    def gain_norm(self) -> float:
        return float(np.linalg.norm(self.gain, 2))

    def summary(self) -> str:
        s = self.spec
        return "\n".join(
            [
                f"H-infinity design, LMIs at sampled states (n = {s.n} joints): {self.states} "
                f"states after {self.rounds} rounds, |dq| <= {np.round(s.dq_max, 4).tolist()} "
                "rad/s",
                f"  weights h = {_short(s.h)}, d = {_short(s.d)}; gamma {self.gamma:.4g} "
                f"({self.gamma / self.gamma_min:.2f} x the smallest feasible {self.gamma_min:.4g})",
                f"  gain (D^T D)^-1 B2^T P at the nominal pose: norm {self.gain_norm:.4g} "
                f"(max over the sampled poses {self.gain_norm_max:.4g}) rad per rad/s",
                f"  solver {self.solver_status}; {self.solve_time:.1f} s of SDPs, "
                f"{self.seconds:.1f} s in all",
                f"  sampled certificate (evidence, not a proof): worst eigenvalue of (9) / m0^2 "
                f"{self.worst_sampled:.4g} at {self.n_certificate} fresh random states, "
                f"{self.adversarial:.4g} by the adversarial search (m0 = {self.scale:.4g} kg m^2)",
            ]
        )

    def to_dict(self) -> dict:
        return {
            "format": SAMPLED_FORMAT,
            "kind": self.kind,
            "spec": self.spec.key(),
            "P": self.P.tolist(),
            "Q": self.Q.tolist(),
            "gamma": self.gamma,
            "gamma_min": self.gamma_min,
            "H": self.H.tolist(),
            "D": self.D.tolist(),
            "scale": self.scale,
            "states": self.states,
            "rounds": self.rounds,
            "solver": self.solver,
            "solver_status": self.solver_status,
            "solve_time": self.solve_time,
            "seconds": self.seconds,
            "certificate": {
                "kind": "sampled: evidence, not a proof",
                "worst_sampled_eig": self.worst_sampled,
                "worst_state": self.worst_state,
                "adversarial_eig": self.adversarial,
                "adversarial_state": self.adversarial_state,
                "n_samples": self.n_certificate,
                "units": "eigenvalues of (9) divided by m0^2",
            },
            "gain": self.gain.tolist(),
            "gain_norm": self.gain_norm,
            "gain_norm_max": self.gain_norm_max,
            "record": self.record,
        }

    def to_json(self, extra: dict | None = None) -> str:
        return json.dumps({**self.to_dict(), **(extra or {})}, indent=1, allow_nan=False) + "\n"

    @classmethod
    def from_dict(cls, data: dict, params: ChainParams) -> SampledDesign:
        if data.get("format") != SAMPLED_FORMAT:
            raise ValueError(f"not a sampled design of format {SAMPLED_FORMAT!r}")
        k = data["spec"]
        spec = SampledSpec(
            params=params, h=k["h"], d=k["d"], gamma=k["gamma"], gamma_factor=k["gamma_factor"],
            q_range=np.array(k["q_range"]), dq_max=np.array(k["dq_max"]),
            mass_range=tuple(k["mass_range"]), stiffness_range=tuple(k["stiffness_range"]),
            nominal_q=np.array(k["nominal_q"]), q_weight=np.array(k["q_weight"]),
            solver=k["solver"], q_floor=k["q_floor"],
            lmi_margin=k["lmi_margin"], n_initial=k["n_initial"], n_check=k["n_check"],
            max_rounds=k["max_rounds"], n_samples=k["n_samples"],
            adversarial_starts=k["adversarial_starts"], seed=k["seed"], tol=k["tol"],
        )  # fmt: skip
        c = data["certificate"]
        return cls(
            spec=spec, P=np.array(data["P"]), Q=np.array(data["Q"]), gamma=data["gamma"],
            gamma_min=data["gamma_min"], scale=data["scale"], states=data["states"],
            rounds=data["rounds"], solver=data["solver"], solver_status=data["solver_status"],
            solve_time=data["solve_time"], seconds=data["seconds"],
            worst_sampled=c["worst_sampled_eig"], worst_state=c["worst_state"],
            adversarial=c["adversarial_eig"], adversarial_state=c["adversarial_state"],
            n_certificate=c["n_samples"], gain=np.array(data["gain"]),
            gain_norm_max=data["gain_norm_max"], record=data.get("record", {}),
        )  # fmt: skip


def _short(v) -> str:
    v = np.asarray(v, float)
    if v.ndim == 2:
        return f"an {v.shape[0]} x {v.shape[1]} matrix (norm {np.linalg.norm(v, 2):.4g})"
    return f"{v[0]:.4g}" if np.all(v == v[0]) else "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def _gain(P, q, params: ChainParams, D) -> np.ndarray:
    M = np.asarray(rigid_body.mass_matrix(q, params), float)
    K = np.diag(np.asarray(params.stiffness, float))
    return np.linalg.solve(D.T @ D, K @ np.linalg.solve(M, P))


# --------------------------------------------------------------------------- #
# The design
# --------------------------------------------------------------------------- #


def _block_values(data, Q, mu) -> np.ndarray:
    """(N,): the largest eigenvalue of each imposed block + margin I at (Q, mu) (<= 0: holds)."""
    F0, Fi, F_mu = data
    n = Q.shape[0]
    x = [Q[a, b] for a in range(n) for b in range(a, n)]
    F = F0 + sum(v * Fm for v, Fm in zip(x, Fi, strict=True)) + mu * F_mu
    return -np.linalg.eigvalsh(F)[:, 0]


def _take_data(data, index):
    F0, Fi, F_mu = data
    return F0[index], [F[index] for F in Fi], F_mu[index]


def _join_data(a, b):
    return (
        np.concatenate([a[0], b[0]]),
        [np.concatenate([x, y]) for x, y in zip(a[1], b[1], strict=True)],
        np.concatenate([a[2], b[2]]),
    )


def _certify(spec, P, gamma, scale, corners, rng) -> dict:
    """The sampled certificate of a design (scaled P): (9) at spec.n_samples fresh poses at
    every speed corner and at as many fresh states inside the box, and the adversarial
    search from the worst of them and from random poses; "ok" when every eigenvalue is
    <= spec.tol, with the states that violate it ("violators") otherwise."""
    q, f, k = _random_poses(spec, spec.n_samples, rng)
    values = _hji_corners(spec, P, gamma, q, f, k, scale, corners)
    i, v = divmod(int(np.argmax(values)), corners.shape[0])
    inside = _random_states(spec, spec.n_samples, rng, corners=0.0)
    e_in = _hji_states(spec, P, gamma, inside.q, inside.dq, inside.f, inside.k, scale)
    order = np.argsort(-values.max(axis=1))[:8]
    q_r, f_r, k_r = _random_poses(spec, spec.adversarial_starts, rng)
    starts_q = np.vstack([q[order], q_r])
    starts_f = np.concatenate([f[order], f_r])
    starts_k = np.concatenate([k[order], k_r])
    first = _hji_corners(spec, P, gamma, q_r, f_r, k_r, scale, corners)
    dq_s = np.vstack([corners[np.argmax(values[order], axis=1)], corners[np.argmax(first, axis=1)]])
    q_adv = _ascent(spec, P, gamma, starts_q, dq_s, starts_f, starts_k, scale, iters=60)
    values_adv = _hji_corners(spec, P, gamma, q_adv, starts_f, starts_k, scale, corners)
    ai, av = divmod(int(np.argmax(values_adv)), corners.shape[0])
    worst_sampled = float(max(values[i, v], e_in.max()))
    adversarial = float(values_adv[ai, av])
    bad = _violators(values, spec.tol, 3)
    bad_adv = _violators(values_adv, spec.tol, 3)
    violators = _States(
        np.array([q[j] for j, _ in bad] + [q_adv[j] for j, _ in bad_adv]).reshape(-1, spec.n),
        np.array([corners[c] for _, c in bad] + [corners[c] for _, c in bad_adv]).reshape(
            -1, spec.n
        ),
        np.array([f[j] for j, _ in bad] + [starts_f[j] for j, _ in bad_adv]),
        np.array([k[j] for j, _ in bad] + [starts_k[j] for j, _ in bad_adv]),
    )
    inside_bad = np.flatnonzero(e_in > spec.tol)
    violators.extend(inside.take(inside_bad[np.argsort(-e_in[inside_bad])][: 2 * spec.n]))
    return {
        "ok": worst_sampled <= spec.tol and adversarial <= spec.tol,
        "worst_sampled": worst_sampled,
        "worst_state": _States(
            q[i : i + 1], corners[v : v + 1], f[i : i + 1], k[i : i + 1]
        ).to_dict(0),
        "adversarial": adversarial,
        "adversarial_state": _States(
            q_adv[ai : ai + 1], corners[av : av + 1], starts_f[ai : ai + 1], starts_k[ai : ai + 1]
        ).to_dict(0),
        "n": int(values.size + e_in.size),
        "poses": q,
        "violators": violators,
    }


def solve_sampled_design(spec: SampledSpec, progress=None) -> SampledDesign:
    """The design of `spec` by constraint generation, with its sampled certificate; raises
    InfeasibleDesign (no Q at the states), SolverStatusError (no solver solved it) or
    VerificationError (the certificate found a violation).

    Each round solves the SDP on an active set (the states whose blocks were within
    ACTIVE_SLACK of binding at the last answer, and the new violators), checks the answer
    on a pool of every state imposed so far, on fresh poses at every speed corner and after
    an ascent from the worst of them, and adds what it violates; it ends when nothing is
    violated. The SDPs stay small (Clarabel's time grows faster than linearly with the
    number of blocks), the pool keeps every state ever needed."""
    say = progress or (lambda _msg: None)
    start = time.perf_counter()
    rng = np.random.default_rng(spec.seed)
    scale = spec.inertia_scale()
    n = spec.n
    corners = speed_corners(spec)
    cert_rng = np.random.default_rng([spec.seed, 1])  # the certificate's own stream
    # the first states: random poses, each at a few random corners of the speed box
    q0, f0, k0 = _random_poses(spec, spec.n_initial or 4 * n, rng)
    picks = rng.integers(0, corners.shape[0], (q0.shape[0], 4))
    pool = _States(
        np.repeat(q0, 4, axis=0), corners[picks.ravel()], np.repeat(f0, 4), np.repeat(k0, 4)
    )
    pool_data = _lmi_data(spec, pool, scale)
    active = np.arange(len(pool))
    solve_time, rounds = 0.0, 0
    gamma = spec.gamma
    gamma_min = math.nan
    result = None
    for rounds in range(1, spec.max_rounds + 1):
        data = _take_data(pool_data, active)
        if rounds == 1:
            ref = _solve_with_fallback(
                spec, data, None, lambda r, d=data: _block_worst(d, r.Q, r.mu) <= spec.lmi_margin
            )
            solve_time += ref.seconds
            if ref.outcome == "infeasible" or (ref.Q is not None and ref.mu <= 0):
                raise InfeasibleDesign(
                    "speed_box",
                    f"no Q satisfies the LMIs at the design states for any gamma: the speeds "
                    f"|dq| <= {np.round(spec.dq_max, 3).tolist()} rad/s make the Coriolis terms "
                    "too large for the weights",
                    "lower the speed bound (design.speed_bound) or the disturbance "
                    "(disturbance.amplitude), or raise the input weight (design.d)",
                )
            if ref.Q is None:
                raise SolverStatusError(
                    f"no solver solved the smallest-gamma problem: {ref.status}"
                )
            gamma_min = 1.0 / math.sqrt(ref.mu)
            if spec.gamma is None:
                gamma = spec.gamma_factor * gamma_min
            elif spec.gamma <= gamma_min:
                raise InfeasibleDesign(
                    "gamma",
                    f"design.gamma = {spec.gamma:g} is below the smallest gamma feasible at the "
                    f"design states, {gamma_min:.4g}",
                    f"raise design.gamma above {gamma_min:.4g} (or leave it null: "
                    f"{spec.gamma_factor:g} x the smallest)",
                )
        mu = 1.0 / gamma**2
        result = _solve_with_fallback(
            spec, data, mu, lambda r, d=data, m=mu: _block_worst(d, r.Q, m) <= spec.lmi_margin
        )
        solve_time += result.seconds
        if result.outcome == "infeasible":
            raise InfeasibleDesign(
                "gamma",
                f"gamma = {gamma:.4g} is infeasible at the design states (the smallest at the "
                f"first states was {gamma_min:.4g})",
                "raise design.gamma (or its factor over the smallest)",
            )
        if result.Q is None:
            raise SolverStatusError(f"no solver solved the fixed-gamma problem: {result.status}")
        P = np.linalg.inv(result.Q)
        # the pool: every state imposed so far
        values_pool = _block_values(pool_data, result.Q, mu)
        # fresh poses, each at every corner of the speed box
        q, f, k = _random_poses(spec, spec.n_check, rng)
        values = _hji_corners(spec, P, gamma, q, f, k, scale, corners)
        bad = _violators(values, 0.0, 3)
        # the ascent from the worst poses (their worst corner held), then every corner again
        worst = np.argsort(-values.max(axis=1))[: 2 * n]
        dq_w = corners[np.argmax(values[worst], axis=1)]
        q_up = _ascent(spec, P, gamma, q[worst], dq_w, f[worst], k[worst], scale)
        values_up = _hji_corners(spec, P, gamma, q_up, f[worst], k[worst], scale, corners)
        bad_up = _violators(values_up, 0.0, 3)
        pool_bad = np.flatnonzero(values_pool > spec.lmi_margin * 0.5)
        say(
            f"  round {rounds}: {len(active)} of {len(pool)} states imposed; worst of (9) / m0^2 "
            f"at {spec.n_check} fresh poses x {corners.shape[0]} speed corners "
            f"{values.max():.3g}, after the ascent {values_up.max():.3g}; "
            f"{len(pool_bad)} pool states violated"
        )
        certificate = None
        if not bad and not bad_up and not len(pool_bad):
            # the certificate, on poses this loop has not seen; what it finds is designed in
            certificate = _certify(spec, P, gamma, scale, corners, cert_rng)
            say(
                f"  certificate: worst of (9) / m0^2 {certificate['worst_sampled']:.3g} at "
                f"{certificate['n']} fresh states, adversarial {certificate['adversarial']:.3g}"
            )
            if certificate["ok"]:
                break
        bad = sorted(bad, key=lambda iv: -values[iv])[: 4 * n]
        fresh = _States(
            np.array([q[i] for i, _ in bad] + [q_up[i] for i, _ in bad_up]).reshape(-1, n),
            np.array([corners[v] for _, v in bad] + [corners[v] for _, v in bad_up]).reshape(-1, n),
            np.array([f[i] for i, _ in bad] + [f[worst][i] for i, _ in bad_up]),
            np.array([k[i] for i, _ in bad] + [k[worst][i] for i, _ in bad_up]),
        )
        if certificate is not None:
            fresh.extend(certificate["violators"])
        keep = np.union1d(active[values_pool[active] > -ACTIVE_SLACK], pool_bad)
        if len(fresh):
            pool_data = _join_data(pool_data, _lmi_data(spec, fresh, scale))
            new = np.arange(len(pool), len(pool) + len(fresh))
            pool.extend(fresh)
        else:
            new = np.zeros(0, int)
        active = np.union1d(keep, new)
    else:
        raise VerificationError(
            f"the sampled design did not converge in {spec.max_rounds} rounds: (9) is still "
            "violated at fresh states (lower the speed bound design.speed_bound, or raise "
            "design.gamma)"
        )
    states = pool
    P_scaled = np.linalg.inv(result.Q)
    worst_sampled, adversarial = certificate["worst_sampled"], certificate["adversarial"]
    q = certificate["poses"]
    P = P_scaled * scale**2
    gains = [np.linalg.norm(_gain(P, qq, spec.params, spec.D), 2) for qq in q[:200]]
    return SampledDesign(
        spec=spec,
        P=P,
        Q=np.linalg.inv(P),
        gamma=float(gamma),
        gamma_min=float(gamma_min),
        scale=scale,
        states=len(states),
        rounds=rounds,
        solver=result.solver,
        solver_status=result.status,
        solve_time=solve_time,
        seconds=time.perf_counter() - start,
        worst_sampled=worst_sampled,
        worst_state=certificate["worst_state"],
        adversarial=adversarial,
        adversarial_state=certificate["adversarial_state"],
        n_certificate=certificate["n"],
        gain=_gain(P, spec.nominal_q, spec.params, spec.D),
        gain_norm_max=float(max(gains)),
    )


def static_gain(params: ChainParams, h: float, d: float, q, gamma: float) -> float | None:
    """The largest entry of the gain (D^T D)^-1 B2^T P at pose q of the design whose LMI is
    imposed at rest at q only (the Coriolis terms vanish there): milliseconds, for rules
    that compare weights; None when it has no solution."""
    q = np.asarray(q, float)
    spec = SampledSpec(params=params, h=h, d=d, gamma=gamma, dq_max=np.zeros(params.n), nominal_q=q)
    scale = spec.inertia_scale()
    states = _States(q[None, :], np.zeros((1, params.n)), np.ones(1), np.ones(1))
    r = _solve(spec, _lmi_data(spec, states, scale), 1.0 / gamma**2, spec.solver)
    if r.Q is None:
        return None
    return float(np.max(np.abs(_gain(np.linalg.inv(r.Q) * scale**2, q, params, spec.D))))
