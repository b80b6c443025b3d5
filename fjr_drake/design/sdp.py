"""The semidefinite programs of the design, in Drake's MathematicalProgram and in cvxpy.

`solve_design` (Drake) and `solve_design_cvxpy` (the cross-check) run the same
stages: the smallest gamma (reference), then the selection rule of the spec.
Neither returns an answer that `certificate.verify` has not accepted.

Units. Each SDP is solved in the arm's own units (`sdp_units`): Q = q_u Q^ and the
first block row and column of (19) multiplied by sigma (a congruence), with q_u and
sigma the powers of ten that bring the arm's natural scales of Q and of K (D^T D)^-1 K
within a decade of one (`sdp_units`). q_floor and lmi_margin are read in those units. The same arm
in other units, or scaled as a whole (every mass, inertia, stiffness and weight times
a factor), is then the same problem for the solver; an arm whose scales are already
within a decade of SI's (the paper's) is solved exactly as written.

Solvers. Each SDP goes to `spec.solver` first and, with `spec.solver_fallback`, to
the other solvers Drake ships (clarabel, scs, csdp) when it stops short. An answer a
solver calls almost solved (Clarabel "AlmostSolved", SCS "solved inaccurate", CSDP
"partial success") is used only if the vertex LMIs hold at it (`_vertex_check`); the
final design is verified in full (vertices, sampled states, adversarial search) in
any case, and one that fails is refused or solved by the next solver.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from fjr_drake.design.certificate import verify
from fjr_drake.design.polytope import (
    Vertex,
    build_vertices,
    controller_gain,
    cos_range,
    frozen_array,
    gain_bound_matrix,
    mismatch_factor,
    unique_values,
    weight_gamma_bound,
)
from fjr_drake.design.result import LmiDesign
from fjr_drake.design.spec import BACKENDS, MIN_GAMMA_SLACK, REFERENCE_STATE_TIME, DesignSpec
from fjr_drake.errors import InfeasibleDesign, SolverStatusError, VerificationError
from fjr_drake.model.dynamics import mass_matrix, stiffness_matrix

__all__ = [
    "FALLBACK_ORDER",
    "SdpUnits",
    "compare_polytopes",
    "sdp_units",
    "solve_P",
    "solve_design",
    "solve_design_cvxpy",
    "solver_options",
    "solver_order",
    "solver_status",
]

# Solver accuracy, far below lmi_margin. Clarabel at 1e-10 ends some of the
# gain-bound problems "AlmostSolved" (which we refuse); 1e-9 solves them all.
# SCS is first order: the smallest-gamma problem takes it ~4e4 iterations (~2.5 s).
_CLARABEL_TOL = 1e-9
_SCS_EPS = 1e-8
_SCS_MAX_ITERS = 200_000
# SCS as a fallback, or on the degenerate smallest-gamma problem: ~3e3 to 1e4 iterations
# per second on these programs, so an attempt that does not converge costs a second or
# two, not the minutes of _SCS_MAX_ITERS (the regular stages converge within ~1e4).
_SCS_FALLBACK_ITERS = 10_000


@dataclass(frozen=True)
class _Stage:
    """One SDP: maximise t (Q >= t I) at fixed mu, or maximise mu >= 0."""

    maximise: str  # "t" or "mu"
    mu: float | None  # fixed 1/gamma^2, or None when mu is the objective
    gain_bound: float | None  # impose the gain bound (gain_bound_matrix) if not None


@dataclass(frozen=True)
class _StageResult:
    outcome: str  # "solved", "almost" (a point the solver did not call solved), "infeasible"
    # or "failed"
    status: str  # the solver's own words
    Q: np.ndarray | None
    mu: float | None
    solve_time: float
    solver: str = ""  # the solver that gave this outcome


#: The order in which the solvers are tried after `spec.solver` (Drake ships all three):
#: the interior-point methods first (a few tenths of a second each here), the first-order
#: SCS last (seconds, up to _SCS_FALLBACK_ITERS iterations).
FALLBACK_ORDER = ("clarabel", "csdp", "scs")


@dataclass(frozen=True)
class SdpUnits:
    """The scaling of the SDPs (module docstring): Q = q Q^, and (19) congruent with
    diag(sigma I, I). Both powers of ten; 1 for an arm at SI's scale."""

    q: float
    sigma: float

    def to_dict(self) -> dict:
        return {"q": self.q, "sigma": self.sigma}


def _decade(x: float) -> float:
    """The power of ten that brings x > 0 within a decade of one, nearest to one:
    1 for x in (0.1, 10), else 10^k with x / 10^k in [1, 10) (x > 1) or (0.1, 1] (x < 1)."""
    return 10.0 ** math.trunc(math.log10(x))


def sdp_units(spec: DesignSpec) -> SdpUnits:
    """The arm's units of the SDPs: sigma = 1 / sqrt(lambda_min(K (D^T D)^-1 K)) (the
    constant block of W, smallest stiffness) and q = 1 / (sigma h0 ||M(q2 = 0)||), the
    scale of Q at which M Q H^T is of order one in the scaled (19) for the reference
    state weight h0 = d REFERENCE_STATE_TIME (d the largest singular value of D), each
    rounded by `_decade`. The unit of Q does not depend on H, so the designs of one arm
    with different state weights share it. The paper's arm (d = 1000) has sigma = 0.83
    and q = 0.11: both units are 1, and its SDPs are solved exactly as written."""
    K = spec.stiffness_range[0] * np.asarray(stiffness_matrix(spec.params), dtype=float)
    D = spec.D_matrix
    kk = float(np.linalg.eigvalsh(K @ np.linalg.solve(D.T @ D, K.T))[0])
    sigma = 1.0 / math.sqrt(kk)
    M = np.asarray(mass_matrix(np.zeros(2), spec.params), dtype=float)
    h0 = REFERENCE_STATE_TIME * float(np.linalg.norm(D, 2))
    q = 1.0 / (sigma * h0 * np.linalg.norm(M, 2))
    return SdpUnits(q=_decade(q), sigma=_decade(sigma))


def solver_options(name: str, fallback: bool = False):
    """(Drake solver, its SolverOptions) of `name` at this package's accuracy; raises
    SolverStatusError where this Drake build lacks it."""
    from pydrake.solvers import (
        ClarabelSolver,
        CsdpSolver,
        RemoveFreeVariableMethod,
        ScsSolver,
        SolverOptions,
    )

    options = SolverOptions()
    if name == "clarabel":
        solver = ClarabelSolver()
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            options.SetOption(ClarabelSolver.id(), key, _CLARABEL_TOL)
    elif name == "scs":
        solver = ScsSolver()
        for key in ("eps_abs", "eps_rel"):
            options.SetOption(ScsSolver.id(), key, _SCS_EPS)
        iters = _SCS_FALLBACK_ITERS if fallback else _SCS_MAX_ITERS
        options.SetOption(ScsSolver.id(), "max_iters", iters)
    else:
        solver = CsdpSolver()
        # Q's entries, t and mu are free variables; the slack-pair method avoids
        # the null-space computation (and its warning) of the default.
        options.SetOption(
            CsdpSolver.id(),
            "drake::RemoveFreeVariableMethod",
            int(RemoveFreeVariableMethod.kTwoSlackVariables),
        )
    if not solver.available() or not solver.enabled():
        raise SolverStatusError(f"solver {name!r} is not available in this Drake build")
    return solver, options


def solver_status(result, solver_name: str) -> tuple[str, bool]:
    """(Drake's result code with the solver's own status, as text; whether the solver
    itself calls it solved). Drake's kSolutionFound may cover a reduced-accuracy
    answer; the solver says (Clarabel "Solved", SCS status 1 = SCS_SOLVED, CSDP return
    code 0)."""
    details = result.get_solver_details()
    native = {
        "clarabel": lambda: (details.status, details.status == "Solved"),
        "scs": lambda: (f"scs_status {details.scs_status}", details.scs_status == 1),
        "csdp": lambda: (f"return_code {details.return_code}", details.return_code == 0),
    }[solver_name]
    native_status, solved = native()
    return f"{result.get_solution_result().name} ({native_status})", solved


def _drake_program(spec: DesignSpec, vertices: Sequence[Vertex], stage: _Stage):
    """The stage as a MathematicalProgram in the units of `sdp_units`: one LMI per vertex,
    from `vertex_matrix`. Returns (prog, Q^ (the decision variables), mu, units)."""
    from pydrake.solvers import MathematicalProgram

    units = sdp_units(spec)
    prog = MathematicalProgram()
    n = 2
    Q_hat = prog.NewSymmetricContinuousVariables(n, "Q")
    Q = Q_hat if units.q == 1.0 else units.q * Q_hat
    eye = np.eye(n)
    if stage.mu is None:
        mu = prog.NewContinuousVariables(1, "mu")[0]
        prog.AddBoundingBoxConstraint(0.0, np.inf, mu)
        prog.AddLinearCost(-mu)
    else:
        mu = stage.mu
    H, D = spec.H_matrix, spec.D_matrix
    p = H.shape[0]
    scale = np.concatenate([np.full(n, units.sigma), np.ones(p)])
    for v in vertices:
        X = v.matrix(Q, mu, H, D)
        # -X - margin I >= 0; symmetrised so that the symbolic entries match exactly.
        S = -0.5 * (X + X.T)
        if units.sigma != 1.0:
            S = scale[:, None] * S * scale[None, :]
        prog.AddLinearMatrixInequalityConstraint(S - spec.lmi_margin * np.eye(n + p))
    prog.AddLinearMatrixInequalityConstraint(Q_hat - spec.q_floor * eye)
    if stage.maximise == "t":
        t = prog.NewContinuousVariables(1, "t")[0]
        prog.AddLinearMatrixInequalityConstraint(Q_hat - t * eye)
        prog.AddLinearCost(-t)
    if stage.gain_bound is not None:
        for c in unique_values(cos_range(spec.q2_range)):
            G = gain_bound_matrix(Q_hat, c, spec)
            prog.AddLinearMatrixInequalityConstraint(
                0.5 * (G + G.T) - eye / (stage.gain_bound * units.q)
            )
    return prog, Q_hat, mu, units


def _solve_stage_drake(spec: DesignSpec, vertices, stage: _Stage, solver_name: str, fallback=False):
    from pydrake.solvers import SolutionResult

    # Drake's symbolic Expression NaN-boxes its values, and numpy's object-dtype
    # matmul loops then report the FE_INVALID flag left by Drake's internal
    # comparisons as "invalid value encountered in matmul". No floating-point
    # arithmetic of ours happens while building the program, so that report is
    # silenced here only.
    with np.errstate(invalid="ignore"):
        prog, Q_hat, mu, units = _drake_program(spec, vertices, stage)
    solver, options = solver_options(solver_name, fallback)
    start = time.perf_counter()
    result = solver.Solve(prog, None, options)
    elapsed = time.perf_counter() - start
    code = result.get_solution_result()
    status, native_solved = solver_status(result, solver_name)
    if code == SolutionResult.kSolutionFound:
        Qv = units.q * np.asarray(result.GetSolution(Q_hat), dtype=float)
        muv = float(result.GetSolution(mu)) if stage.mu is None else stage.mu
        outcome = "solved" if native_solved else "almost"
        return _StageResult(outcome, status, Qv, muv, elapsed, solver_name)
    if code in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
        return _StageResult("infeasible", status, None, None, elapsed, solver_name)
    return _StageResult("failed", status, None, None, elapsed, solver_name)


def _solve_stage_cvxpy(spec: DesignSpec, vertices, stage: _Stage, solver_name: str, fallback=False):
    """The same stage written directly in cvxpy's algebra (an independent formulation),
    in the same units (`sdp_units`)."""
    import cvxpy as cp

    n = 2
    H, D = spec.H_matrix, spec.D_matrix
    p = H.shape[0]
    units = sdp_units(spec)
    k_r_k = [
        mismatch_factor(v.mass_factor, v.stiffness_factor) * (v.K @ np.linalg.solve(D.T @ D, v.K.T))
        for v in vertices
    ]
    Q_hat = cp.Variable((n, n), symmetric=True)
    Q = units.q * Q_hat
    constraints = [Q_hat >> spec.q_floor * np.eye(n)]
    if stage.mu is None:
        mu = cp.Variable()
        constraints.append(mu >= 0)
        objective = cp.Maximize(mu)
    else:
        mu = stage.mu
    sigma = units.sigma
    for v, krk in zip(vertices, k_r_k, strict=True):
        cross = -v.C @ Q @ v.M.T
        W = cross + cross.T + krk + mu * np.eye(n)
        MQH = v.M @ Q @ H.T
        block = cp.bmat([[sigma**2 * W, sigma * MQH], [sigma * MQH.T, -np.eye(p)]])
        constraints.append(block << -spec.lmi_margin * np.eye(n + p))
    if stage.maximise == "t":
        t = cp.Variable()
        constraints.append(Q_hat >> t * np.eye(n))
        objective = cp.Maximize(t)
    if stage.gain_bound is not None:
        K = np.asarray(stiffness_matrix(spec.params), dtype=float)
        for c in unique_values(cos_range(spec.q2_range)):
            M = np.asarray(mass_matrix(np.array([0.0, math.acos(c)]), spec.params), dtype=float)
            X = Q_hat @ M @ np.linalg.solve(K, D.T @ D)
            constraints.append((X + X.T) / 2 >> np.eye(n) / (stage.gain_bound * units.q))
    problem = cp.Problem(objective, constraints)
    if solver_name == "clarabel":
        keys = ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio")
        solver, opts = cp.CLARABEL, dict.fromkeys(keys, _CLARABEL_TOL)
    elif solver_name == "scs":
        solver, opts = (
            cp.SCS,
            {
                "eps_abs": _SCS_EPS,
                "eps_rel": _SCS_EPS,
                "max_iters": _SCS_FALLBACK_ITERS if fallback else _SCS_MAX_ITERS,
            },
        )
    else:
        raise ValueError("cvxpy has no CSDP interface; use solver 'clarabel' or 'scs'")
    start = time.perf_counter()
    # cvxpy reports an inaccurate solution with a UserWarning as well as with its
    # status; the status is what we act on (an inaccurate point is checked at the
    # vertices before it is used), so the warning is recorded into the status text
    # instead of being emitted.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            problem.solve(solver=solver, **opts)
        except cp.error.SolverError as exc:
            return _StageResult("failed", f"SolverError: {exc}", None, None, 0.0, solver_name)
    elapsed = time.perf_counter() - start
    status = str(problem.status)
    if caught:
        status += " (" + "; ".join(str(w.message) for w in caught) + ")"
    if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and Q_hat.value is not None:
        muv = float(mu.value) if stage.mu is None else stage.mu
        outcome = "solved" if problem.status == cp.OPTIMAL else "almost"
        Qv = units.q * np.asarray(Q_hat.value, dtype=float)
        return _StageResult(outcome, status, Qv, muv, elapsed, solver_name)
    if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return _StageResult("infeasible", status, None, None, elapsed, solver_name)
    return _StageResult("failed", status, None, None, elapsed, solver_name)


#: The solvers each back end can use (cvxpy has no CSDP interface).
_BACKEND_SOLVERS = {"drake": ("clarabel", "scs", "csdp"), "cvxpy": ("clarabel", "scs")}


_BACKENDS: dict[str, Callable[..., _StageResult]] = {
    "drake": _solve_stage_drake,
    "cvxpy": _solve_stage_cvxpy,
}


#: The solvers that follow `spec.solver` on the degenerate reference problem (the smallest
#: gamma, whose optimum has Q at its floor): the interior-point ones only. SCS stops short
#: there and on the bisection that replaces it, seconds to tens of seconds per SDP near the
#: boundary (93 s for one arm's smallest gamma, measured), where Clarabel takes 0.02 s; as
#: the first solver it gets its short budget there.
REFERENCE_FALLBACK = ("clarabel", "csdp")


def solver_order(spec: DesignSpec, backend: str = "drake", fallback=True) -> tuple:
    """The solvers a stage goes to, in order: `spec.solver`, then (with `fallback` and
    `spec.solver_fallback`) the others of FALLBACK_ORDER the back end has; `fallback` may
    also be the tuple of the solvers allowed to follow."""
    available = _BACKEND_SOLVERS[backend]
    if spec.solver not in available:
        raise ValueError(
            f"backend {backend!r} has no {spec.solver!r} interface; use one of {available}"
        )
    if not (fallback and spec.solver_fallback):
        return (spec.solver,)
    allowed = FALLBACK_ORDER if fallback is True else fallback
    others = (s for s in FALLBACK_ORDER if s in available and s in allowed and s != spec.solver)
    return (spec.solver, *others)


def _vertex_check(spec: DesignSpec, vertices: Sequence[Vertex], stage: _Stage, r: _StageResult):
    """(ok, why not): whether the point of a stage result satisfies the stage's LMIs to the
    certificate's tolerance: Q symmetric positive definite, Q >= q_floor I, every vertex
    matrix (19) <= tol, and the gain bound when the stage imposes it."""
    Q = np.asarray(r.Q, dtype=float)
    if not np.all(np.isfinite(Q)) or r.mu is None or not math.isfinite(r.mu) or r.mu <= 0.0:
        return False, "not finite"
    Q = 0.5 * (Q + Q.T)
    q_min = float(np.linalg.eigvalsh(Q)[0])
    if q_min < spec.q_floor * sdp_units(spec).q * (1.0 - 1e-6):
        return False, f"lambda_min(Q) = {q_min:.3g} below the floor"
    H, D = spec.H_matrix, spec.D_matrix
    worst = max(float(np.linalg.eigvalsh(v.matrix(Q, r.mu, H, D))[-1]) for v in vertices)
    if worst > spec.tol:
        return False, f"vertex LMI (19) violated by {worst:.3g}"
    if stage.gain_bound is not None:
        for c in unique_values(cos_range(spec.q2_range)):
            G = gain_bound_matrix(Q, c, spec)
            low = float(np.linalg.eigvalsh(0.5 * (G + G.T))[0]) - 1.0 / stage.gain_bound
            if low < -spec.tol:
                return False, f"gain bound violated by {-low:.3g}"
    return True, ""


def _stage_solver(backend: str):
    """solve_stage(spec, vertices, stage, accept=None, fallback=True, short=False) ->
    _StageResult: the stage by each solver of `solver_order` until one solves it or proves
    it infeasible (`fallback` False: by `spec.solver` only; `short`: SCS's fallback budget
    for the first solver too). An "almost"
    answer counts as solved only if `_vertex_check` passes; `accept(result)` (None, or a
    reason to reject) is asked of every solved answer (the final stage's full certificate).
    The status of the result names every solver tried when more than one was."""
    solve = _BACKENDS[backend]

    def solve_stage(spec, vertices, stage, accept=None, fallback=True, short=False):
        tried: list[_StageResult] = []
        for name in solver_order(spec, backend, fallback):
            # a fallback solver (and, with `short`, the first too) gets a short budget
            r = solve(spec, vertices, stage, name, fallback=short or bool(tried))
            if r.outcome == "almost":
                ok, why = _vertex_check(spec, vertices, stage, r)
                if ok:
                    r = dataclasses.replace(
                        r, outcome="solved", status=f"{r.status}, vertex LMIs hold"
                    )
                else:
                    r = dataclasses.replace(
                        r, outcome="failed", status=f"{r.status}, rejected: {why}"
                    )
            if r.outcome == "solved" and accept is not None:
                why = accept(r)
                if why:
                    r = dataclasses.replace(
                        r, outcome="failed", status=f"{r.status}, rejected: {why}"
                    )
            tried.append(r)
            if r.outcome in ("solved", "infeasible"):
                break
        last = tried[-1]
        if len(tried) == 1:
            return last
        status = "; ".join(f"{t.solver}: {t.status}" for t in tried)
        elapsed = sum(t.solve_time for t in tried)
        return dataclasses.replace(last, status=status, solve_time=elapsed)

    return solve_stage


def _infeasible_at_infinite_gamma(spec: DesignSpec, solve_stage) -> InfeasibleDesign:
    """Explain why even gamma -> infinity fails with Q >= q_floor I."""
    still = dataclasses.replace(spec, dq_max=[0.0, 0.0])
    r = solve_stage(still, build_vertices(still), _Stage("mu", None, None))
    if r.outcome == "solved":
        return InfeasibleDesign(
            "speed_bounds_vs_floor",
            f"with Q >= q_floor I (q_floor = {spec.q_floor:g}) the vertex LMIs (19) fail even "
            f"for gamma -> infinity at the speed bounds dq_max = {spec.dq_max} rad/s "
            "(they hold at dq = 0): the Coriolis terms C Q M at the vertices are too large",
            "reduce dq_max (or the q2 range / mass range), or lower q_floor",
        )
    return InfeasibleDesign(
        "floor_vs_weights",
        f"even at dq = 0 and gamma -> infinity, Q >= q_floor I (q_floor = {spec.q_floor:g}) "
        "makes M Q H^T H Q M exceed K (D^T D)^-1 K",
        "lower q_floor, or reduce the state weight H, or reduce the input weight D "
        "(which enlarges K (D^T D)^-1 K; the lower bound d / k_min on gamma falls with it)",
    )


#: Relative width at which the bisection for the smallest gamma stops.
BISECTION_RTOL = 1e-4


def _smallest_gamma_by_bisection(spec: DesignSpec, vertices, solve_stage):
    """(gamma_min, the stage results): the smallest gamma at which the fixed-gamma
    stage is shown feasible, to BISECTION_RTOL, between the weight bound and a feasible
    gamma. A probe that no solver solves counts as not feasible (the result is then an
    upper bound of the smallest gamma, which is on the safe side); if none solves at
    all, the design is refused."""
    probes: list[_StageResult] = []

    def feasible(gamma: float) -> bool:
        r = solve_stage(spec, vertices, _Stage("t", 1.0 / gamma**2, None))
        probes.append(r)
        return r.outcome == "solved"

    lo = weight_gamma_bound(spec)
    hi = 2.0 * lo
    while not feasible(hi):
        lo, hi = hi, 4.0 * hi
        if hi > 1e8:
            failed = [r for r in probes if r.outcome == "failed"]
            if failed:
                _check(failed[-1], f"fixed-gamma (gamma up to {lo:.3g}) feasibility", spec)
            raise _infeasible_at_infinite_gamma(spec, solve_stage)
    while hi - lo > BISECTION_RTOL * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    return hi, probes


def _check(result: _StageResult, what: str, spec: DesignSpec) -> None:
    if result.outcome != "failed":
        return
    if result.status.startswith(f"{result.solver}: "):  # several solvers were tried
        said = f"no solver solved the {what} problem ({result.status})"
    else:
        said = f"{result.solver} did not solve the {what} problem: status {result.status}"
    raise SolverStatusError(f"{said}; the design refuses to return an unsolved answer")


def _design(spec: DesignSpec, backend: str) -> LmiDesign:
    if backend not in _BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    solve_stage = _stage_solver(backend)
    solver_order(spec, backend)  # refuses a solver the back end does not have
    vertices = build_vertices(spec)
    results: list[_StageResult] = []

    k_min = spec.stiffness_range[0]
    f_max = spec.mass_range[1]
    if mismatch_factor(f_max, k_min) >= 0.0:
        raise InfeasibleDesign(
            "mass_vs_stiffness",
            f"with the mass factor up to {f_max:g} and the stiffness factor down to {k_min:g}, "
            "the nominal u_r (10) pushes the true link error harder than it can be damped: "
            "(9) needs mass_factor < 2 stiffness_factor at every vertex",
            "narrow mass_range or stiffness_range so that mass_range[1] < 2 stiffness_range[0]",
        )
    if spec.gamma is not None and spec.gamma <= weight_gamma_bound(spec):
        raise InfeasibleDesign(
            "gamma_vs_weights",
            f"gamma = {spec.gamma:g} is not above {weight_gamma_bound(spec):.6g} = "
            "1/sqrt(lambda_min(K (D^T D)^-1 K) - margin), which (19) needs at dq = 0 "
            "whatever Q is (stiffness at its smallest factor)",
            f"increase gamma above {weight_gamma_bound(spec):.4g}, or decrease the input "
            "weight D (gamma_min scales like d / k_min)",
        )

    # gamma_min: the smallest gamma with Q >= q_floor I (degenerate: Q -> floor),
    # reported as the reference, and used when gamma is to be chosen. When the solver
    # stops short on it, the interior-point ones are asked (REFERENCE_FALLBACK), then the
    # bisection below, the well-posed way to the same number.
    first = solve_stage(
        spec, vertices, _Stage("mu", None, None), fallback=REFERENCE_FALLBACK, short=True
    )
    results.append(first)
    if first.outcome == "failed":
        # The reference problem is degenerate (its optimum has Q at the floor) and a
        # solver may stop short of "solved" on it; bisect on the well-posed
        # fixed-gamma problem instead (feasible iff that stage solves).
        gamma_min, probes = _smallest_gamma_by_bisection(spec, vertices, solve_stage)
        results.extend(probes)
    elif first.outcome == "infeasible" or first.mu <= 0.0:
        raise _infeasible_at_infinite_gamma(spec, solve_stage)
    else:
        gamma_min = 1.0 / math.sqrt(first.mu)

    gain_bound = None
    if spec.rule == "max_lambda_min":
        gamma = spec.gamma if spec.gamma is not None else spec.gamma_factor * gamma_min
    else:
        gain_bound = spec.gain_bound
        best = solve_stage(spec, vertices, _Stage("mu", None, gain_bound))
        results.append(best)
        _check(best, "smallest-gamma-with-gain-bound", spec)
        if best.outcome == "infeasible" or best.mu <= 0.0:
            raise InfeasibleDesign(
                "gain_bound",
                f"no Q satisfies the vertex LMIs (19) together with the gain bound "
                f"||(D^T D)^-1 B2^T P|| <= {gain_bound:g} (sufficient condition "
                "sym(Q M K^-1 D^T D) >= I / gain_bound), for any gamma",
                "raise gain_bound, or reduce the state weight H relative to D, "
                "or shrink dq_max / the q2 range",
            )
        gamma = (1.0 + MIN_GAMMA_SLACK) / math.sqrt(best.mu)

    passed: list[tuple] = []  # (P, Q, certificate) of the answer that passed
    rejected: list[VerificationError] = []

    def certify(r: _StageResult) -> str:
        """The full certificate of a final answer: "" when it holds, else why not."""
        Q = 0.5 * (r.Q + r.Q.T)
        P = np.linalg.inv(Q)
        P = 0.5 * (P + P.T)
        try:
            passed.append((P, Q, verify(P, Q, gamma, spec, vertices)))
        except VerificationError as exc:
            rejected.append(exc)
            return str(exc)
        return ""

    final = solve_stage(spec, vertices, _Stage("t", 1.0 / gamma**2, gain_bound), accept=certify)
    results.append(final)
    if final.outcome == "failed" and rejected and len(rejected) == len(solver_order(spec, backend)):
        if len(rejected) == 1:
            raise rejected[0]
        raise VerificationError(f"no solver's answer passed the certificate: {final.status}")
    _check(final, "max-lambda_min(Q)", spec)
    if final.outcome == "infeasible":
        raise InfeasibleDesign(
            "gamma_below_minimum",
            f"gamma = {gamma:.6g} is below the smallest feasible gamma {gamma_min:.6g} for "
            f"these bounds (q2 in {spec.q2_range} rad, |dq| <= {spec.dq_max} rad/s) and "
            f"Q >= {spec.q_floor:g} I",
            f"increase gamma (to about {2 * gamma_min:.3g}, twice the minimum), or shrink "
            "dq_max / the q2 range, or lower q_floor",
        )

    P, Q, certificate = passed[-1]
    lo, hi = spec.q2_range
    grid = np.unique(np.concatenate([np.linspace(lo, hi, 721), [spec.nominal_q2]]))
    gains = controller_gain(P, grid, spec)
    return LmiDesign(
        spec=spec,
        P=frozen_array(P),
        Q=frozen_array(Q),
        gamma=float(gamma),
        gamma_min=float(gamma_min),
        vertices=tuple(vertices),
        solver=final.solver,
        backend=backend,
        status="solved",
        solver_status=final.status,
        solve_time=float(sum(r.solve_time for r in results)),
        n_solves=len(results),
        certificate=certificate,
        gain=frozen_array(controller_gain(P, spec.nominal_q2, spec)),
        gain_norm_max=float(np.max(np.linalg.norm(gains, ord=2, axis=(-2, -1)))),
    )


def solve_design(spec: DesignSpec | None = None, backend: str = "drake") -> LmiDesign:
    """Solve the vertex LMIs (19) and verify the result.

    `backend` "drake" formulates the programs in Drake's MathematicalProgram (the
    default), "cvxpy" in cvxpy's algebra (the cross-check).

    Raises InfeasibleDesign (which condition, what to relax), SolverStatusError (a
    status other than solved) or VerificationError (see `verify`); never
    returns an unverified answer.
    """
    return _design(DesignSpec() if spec is None else spec, backend)


def solve_P(spec: DesignSpec, backend: str = "drake") -> np.ndarray:
    """P = Q^-1 of the max-lambda_min(Q) stage at the spec's fixed gamma, by the solvers of
    `solver_order`, with the vertex LMIs (19) checked at it: for the searches over a weight
    (`design.tuning`, `design.period`), whose chosen design `solve_design` then solves and
    verifies in full. The same program as the last stage of `solve_design`, so the same P.
    Raises InfeasibleDesign or SolverStatusError as `solve_design` does."""
    if spec.gamma is None or spec.rule != "max_lambda_min":
        raise ValueError("solve_P needs a fixed gamma and the rule max_lambda_min")
    solve_stage = _stage_solver(backend)
    vertices = build_vertices(spec)
    stage = _Stage("t", 1.0 / spec.gamma**2, None)
    r = solve_stage(
        spec, vertices, stage, accept=lambda r: _vertex_check(spec, vertices, stage, r)[1]
    )
    _check(r, "max-lambda_min(Q)", spec)
    if r.outcome == "infeasible":
        raise InfeasibleDesign(
            "gamma_below_minimum",
            f"gamma = {spec.gamma:.6g} is below the smallest feasible gamma for these bounds "
            f"(q2 in {spec.q2_range} rad, |dq| <= {spec.dq_max} rad/s)",
            "increase gamma, or shrink dq_max / the q2 range",
        )
    Q = 0.5 * (r.Q + r.Q.T)
    P = np.linalg.inv(Q)
    return 0.5 * (P + P.T)


def solve_design_cvxpy(spec: DesignSpec | None = None) -> LmiDesign:
    """The same design through cvxpy (Clarabel or SCS): the cross-check of `solve_design`."""
    return _design(DesignSpec() if spec is None else spec, "cvxpy")


def compare_polytopes(spec: DesignSpec, sectors=(8, 16), backend: str = "drake") -> list[dict]:
    """The design of `spec` on the box and on sector polytopes, side by side.

    One row per vertex set: its vertex count, the smallest feasible gamma, and at
    the spec's gamma the largest lambda_min(Q), the gain norms, the worst sampled
    eigenvalue of (9) and the adversarial one. A vertex set on which the solver
    fails gets a row with the reason instead of numbers.
    """
    variants = [dataclasses.replace(spec, polytope="box")]
    variants += [dataclasses.replace(spec, polytope="sectors", sectors=n) for n in sectors]
    rows = []
    for variant in variants:
        name = "box" if variant.polytope == "box" else f"sectors ({variant.sectors} arcs)"
        row = {"polytope": name, "vertices": len(build_vertices(variant))}
        try:
            d = solve_design(variant, backend)
        except (SolverStatusError, InfeasibleDesign) as exc:
            row["error"] = str(exc)
        else:
            c = d.certificate
            row.update(
                gamma=d.gamma,
                gamma_min=d.gamma_min,
                lambda_min_q=c.q_min_eig,
                gain_norm=d.gain_norm,
                gain_norm_max=d.gain_norm_max,
                worst_sampled_eig=c.worst_sampled_eig,
                adversarial_eig=c.adversarial_eig,
            )
        rows.append(row)
    return rows
