"""The peer of `fjr bench`: the closed loop as one CasADi graph, integrated by CVODES.

What a control engineer who cares about speed would write: the plant, the
law and the reference as one symbolic graph, its Jacobian by CasADi's AD,
integrated by SUNDIALS CVODES (BDF, Newton with the exact Jacobian),
interpreted by CasADi's virtual machine or compiled to C.

The graph is not a second model: it is the package's own pure functions
(`model.dynamics.state_derivative`, `laws.backstepping.backstepping_torque`,
`laws.baseline.baseline_torque`, and the jets inside them) called on numpy
object arrays of CasADi SX scalars. SX scalars have their own arithmetic and
`cos`/`sin`/`sqrt` methods, so the generic code runs on them unchanged;
`sx_array` (an SX column split into an object array) is the only adapter.

    t ──> reference_sx (P9 during the motion, q0 before, qf after; if_else)
    x ──> the scenario's law (nominal model) ──tau──> state_derivative ──> ode
    p = [the true plant's parameters (15, PARAM_FIELDS order), tau_ext (2), tau_m (2)]

The plant parameters are CasADi parameters, so one integrator serves every
sample of a sweep. The pulse is the last four entries of p, constant on each
piece: the run is integrated piecewise between the pulse edges (`breakpoints`),
each piece by its own CVODES integrator started afresh, so no step crosses a
jump. Mode "compiled" generates C for the DAE and its Jacobian (`jac_<name>`,
which `casadi.external` uses as the derivative, so the Newton matrix is exact in
compiled code too), builds it with the system's C compiler into the package's
cache (keyed by the hash of the source) and loads it.

casadi is imported lazily: `pip install fjr_drake[bench]` (or `[test]`) installs it;
it is no runtime dependency. tests/studies/test_casadi_peer.py checks the
traced right-hand side against the package's functions and a run against
Drake's RK5 reference.
"""

from __future__ import annotations

import itertools
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fjr_drake.codegen.tape import build_library, compiler, source_digest
from fjr_drake.errors import CompilerNotFound
from fjr_drake.laws.backstepping import LAWS, HinfGain, backstepping_torque
from fjr_drake.laws.baseline import baseline_torque
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import PARAM_FIELDS, ArmParams, ParamsView
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import P9, REFERENCE_DERIVATIVES, TrajectorySpec

__all__ = [
    "LOOSE",
    "MODES",
    "TIGHT",
    "CasadiLoop",
    "CasadiRun",
    "breakpoints",
    "casadi",
    "casadi_available",
    "casadi_sweep",
    "compile_functions",
    "loop_graph",
    "reference_sx",
    "sx_array",
]

N_PARAMS = len(PARAM_FIELDS)
#: p = [plant parameters, tau_ext, tau_m]: the link- and motor-side torques (the scenario's
#: `disturbance.side` fills one or both)
N_P = N_PARAMS + 4
MODES = ("interpreted", "compiled")
#: CVODES (rtol, atol) as the issue measured the peer: 2e-10 rad from the RK5 reference.
TIGHT = (1e-10, 1e-12)
#: The loosest decade (rtol = atol) within 1e-6 rad of the RK5 reference, for both
#: controllers (measured: 2.7e-7 rad proposed, 3.3e-7 rad baseline; `fjr bench`
#: measures it again, `casadi_tolerance_ladder`).
LOOSE = (1e-7, 1e-7)
CFLAGS = ("-O2", "-fPIC", "-shared")


def casadi():
    """The casadi module (imported on first use); a clear error if it is missing."""
    try:
        import casadi as ca
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the CasADi peer needs casadi: pip install 'fjr_drake[bench]'") from exc
    return ca


def casadi_available() -> bool:
    try:
        casadi()
    except ImportError:
        return False
    return True


# --------------------------------------------------------------------------- #
# Tracing the package's functions into SX
# --------------------------------------------------------------------------- #


def sx_array(sym) -> np.ndarray:
    """An SX column as a numpy object array of scalar SX: the only adapter needed."""
    out = np.empty(sym.numel(), dtype=object)
    for i in range(sym.numel()):
        out[i] = sym[i]
    return out


def _horner(coefs, s):
    val = 0.0
    for c in reversed(list(coefs)):
        val = val * s + float(c)
    return val


def reference_sx(spec: TrajectorySpec, t) -> np.ndarray:
    """The laws' 10-vector (q_d, dq_d, ddq_d, d3q_d, d4q_d) at time t (SX): the closed
    form of `scenario.signals.reference_at`, with `if_else` for the holds."""
    ca = casadi()
    q0, qf = np.asarray(spec.q0, float), np.asarray(spec.qf, float)
    delta = qf - q0
    s = (t - spec.t0) / spec.duration
    poly = np.polynomial.Polynomial(P9)
    out = []
    for k in range(REFERENCE_DERIVATIVES + 1):
        value = _horner(poly.deriv(k).coef if k else poly.coef, s)
        for j in range(2):
            inside = delta[j] * value / spec.duration**k + (q0[j] if k == 0 else 0.0)
            before = float(q0[j]) if k == 0 else 0.0
            after = float(qf[j]) if k == 0 else 0.0
            out.append(ca.if_else(s <= 0.0, before, ca.if_else(s >= 1.0, after, inside)))
    arr = np.empty(len(out), dtype=object)
    arr[:] = out
    return arr


@dataclass
class LoopGraph:
    """The closed loop's SX graph: ode(t, x, p), the torque and the reference."""

    controller: str
    t: object
    x: object  # 8 states, or 10 for the baseline (its integral of theta_d - theta)
    p: object  # [plant parameters (15), tau_ext (2), tau_m (2)]
    ode: object
    tau: object
    ref: object

    @property
    def nx(self) -> int:
        return self.x.numel()

    def rhs_function(self):
        """(t, x, p) -> (ode, tau, ref), evaluated by CasADi's SX virtual machine."""
        ca = casadi()
        return ca.Function(
            f"fjr_rhs_{self.controller}",
            [self.t, self.x, self.p],
            [self.ode, self.tau, self.ref],
            ["t", "x", "p"],
            ["ode", "tau", "ref"],
        )

    def tau_function(self):
        """(t, x) -> tau: the controller sees neither the true plant nor the disturbance."""
        ca = casadi()
        return ca.Function(f"fjr_tau_{self.controller}", [self.t, self.x], [self.tau])

    def dae_dict(self) -> dict:
        return {"t": self.t, "x": self.x, "p": self.p, "ode": self.ode}

    def dae_function(self):
        """The DAE in the integrator's full signature (t, x, z, p, u) -> (ode, alg, quad,
        zero), z and u empty: what `casadi.integrator` takes as a Function."""
        ca = casadi()
        empty = ca.SX(0, 1)
        return ca.Function(
            f"fjr_dae_{self.controller}",
            [self.t, self.x, empty, self.p, empty],
            [self.ode, empty, empty, empty],
            ca.dyn_in(),
            ca.dyn_out(),
        )


def loop_graph(
    scenario: Scenario, gain: HinfGain | None = None, nominal: ArmParams | None = None
) -> LoopGraph:
    """Trace the true plant (parameters in p), the scenario's law on the nominal model
    and its reference into one SX graph."""
    ca = casadi()
    nominal = ArmParams() if nominal is None else nominal
    baseline = scenario.controller == "baseline"
    if not baseline and scenario.controller not in LAWS:
        raise ValueError(f"no CasADi loop for controller {scenario.controller!r}")
    if not baseline and gain is None:
        from fjr_drake.sim.diagram import load_gain

        gain = load_gain(scenario)
    nx = 10 if baseline else 8
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", nx)
    p = ca.SX.sym("p", N_P)
    xs, ps = sx_array(x), sx_array(p)
    ref = reference_sx(scenario.trajectory, t)
    if baseline:
        tau, zdot = baseline_torque(xs[:8], ref, xs[8:10], nominal, scenario.baseline)
    else:
        tau, _ = backstepping_torque(
            xs, ref, nominal, gain, scenario.backstepping, scenario.controller
        )
        zdot = []
    ext, ext_m = ps[N_PARAMS : N_PARAMS + 2], ps[N_PARAMS + 2 :]
    xdot = dyn.state_derivative(xs[:8], tau, ParamsView(ps[:N_PARAMS]), ext, ext_m)
    return LoopGraph(
        scenario.controller, t, x, p, ca.vertcat(*xdot, *zdot), ca.vertcat(*tau),
        ca.vertcat(*ref),
    )  # fmt: skip


# --------------------------------------------------------------------------- #
# Compiling: CasADi code generation + the C compiler, cached by hash
# --------------------------------------------------------------------------- #


def compile_functions(functions: list, stem: str) -> Path:
    """C for `functions` (one translation unit, CasADi's `CodeGenerator`), built into
    `cache_dir()/casadi/` keyed by the hash of the source, the flags and CasADi's
    version; returns the library's path."""
    ca = casadi()
    cc = compiler()
    if cc is None:
        raise CompilerNotFound("the compiled CasADi peer")
    gen = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    src = gen.dump()
    digest = source_digest("\n".join([src, " ".join(CFLAGS), ca.__version__]))
    return build_library(src, stem, flags=CFLAGS, subdir="casadi", digest=digest)


# --------------------------------------------------------------------------- #
# Piecewise CVODES integration on the scenario's log grid
# --------------------------------------------------------------------------- #


def breakpoints(scenario: Scenario) -> list[float]:
    """0, the pulse edges and t_end: each piece has one constant disturbance."""
    return sorted({0.0, scenario.t_end, *scenario.disturbance.edges(scenario.t_end)})


def cvodes_options(rtol: float, atol: float) -> dict:
    return {
        "reltol": rtol,
        "abstol": atol,
        "linear_multistep_method": "bdf",
        "nonlinear_solver_iteration": "newton",
        "newton_scheme": "direct",
        "max_num_steps": 1_000_000,
    }


@dataclass
class CasadiRun:
    """One run on the scenario's grid: states (nx, N), CVODES's counters, the torque."""

    t: np.ndarray
    x: np.ndarray  # 8 states (+ 2 integral states for the baseline)
    stats: dict
    wall_s: float
    tau: np.ndarray | None = None

    @property
    def q(self) -> np.ndarray:
        return self.x[0:2]


@dataclass
class _Piece:
    integrator: object
    index: np.ndarray  # the grid samples this piece outputs
    keep: np.ndarray  # which of the piece's output times are grid samples
    tau_ext: np.ndarray  # the link- and motor-side torques of the piece (4)
    call: object = None  # the integrator bound to numpy buffers (`_bind`)
    x0: np.ndarray | None = None
    p: np.ndarray | None = None
    xf: np.ndarray | None = None  # (outputs, nx): column-major (nx, outputs)


def _bind(function, args: list, results: list):
    """A zero-argument call of `function` reading `args` and writing `results` in place
    (`Function.buffer()`: no DM conversion; CasADi's matrices are column-major, so a
    numpy array (columns, rows) in C order is the matrix (rows, columns))."""
    buffer, trigger = function.buffer()
    for i, a in enumerate(args):
        buffer.set_arg(i, memoryview(a))
    for i, r in enumerate(results):
        buffer.set_res(i, memoryview(r))

    def call() -> None:
        trigger()

    call.stats = buffer.stats  # the counters of the last call
    call.keepalive = (buffer, trigger, args, results)
    return call


#: CVODES's counters of one run (`CVodeGetIntegratorStats`; nlinsetups: the Newton
#: matrices, i.e. the Jacobians). CasADi's own n_call_* counters are not kept: through
#: `Function.buffer()` they add up over the calls.
STAT_KEYS = ("nsteps", "nfevals", "nlinsetups", "netfails", "nniters")


@dataclass
class CasadiLoop:
    """The closed loop of `scenario` as piecewise CVODES integrators, ready to run.

    `mode`: "interpreted" or "compiled"; `rtol`, `atol`: CVODES's tolerances."""

    scenario: Scenario = field(default_factory=Scenario)
    mode: str = "compiled"
    rtol: float = TIGHT[0]
    atol: float = TIGHT[1]
    gain: HinfGain | None = None

    def __post_init__(self) -> None:
        ca = casadi()
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.scenario.realism.enabled:
            raise ValueError("the CasADi loop models no sampling, saturation or sensors")
        self.graph = loop_graph(self.scenario, self.gain)
        n = round(self.scenario.t_end / self.scenario.log_period) + 1
        self.grid = np.arange(n) * self.scenario.log_period
        tau_map = self.graph.tau_function().map(n)  # serial: one C loop in compiled mode
        if self.mode == "compiled":
            dae = self.graph.dae_function()
            self.library = compile_functions(
                [dae, dae.jacobian(), tau_map], f"fjr_casadi_{self.graph.controller}"
            )
            # jac_<name> in the same library: the exact Jacobian, compiled
            self.dae = ca.external(dae.name(), str(self.library))
            self.tau_map = ca.external(tau_map.name(), str(self.library))
        else:
            self.library = None
            self.dae, self.tau_map = self.graph.dae_dict(), tau_map
        self.disturbance = np.array([self.scenario.disturbance.value_at(t) for t in self.grid]).T
        opts = cvodes_options(self.rtol, self.atol)
        tol = 1e-9 * self.scenario.log_period
        self.pieces = []
        for i, (a, b) in enumerate(itertools.pairwise(breakpoints(self.scenario))):
            inside = (self.grid > a + tol) & (self.grid < b - tol)
            at_end = np.abs(self.grid - b) <= tol
            out_t = np.concatenate([self.grid[inside], [b]])
            keep = np.concatenate([np.ones(inside.sum(), bool), [bool(at_end.any())]])
            integrator = ca.integrator(f"fjr_cvodes_{i}", "cvodes", self.dae, a, out_t, opts)
            spec = self.scenario.disturbance
            tau_ext = spec.sides(spec.value_at(0.5 * (a + b)))
            piece = _Piece(integrator, np.flatnonzero(inside | at_end), keep, tau_ext)
            nx, nt = self.graph.nx, out_t.size
            piece.x0, piece.p, piece.xf = np.zeros(nx), np.zeros(N_P), np.zeros((nt, nx))
            empty = [np.zeros(0)] * (integrator.n_in() - 2)
            args = [piece.x0, empty[0], piece.p, *empty[1:]]
            results = [piece.xf] + [np.zeros(0)] * (integrator.n_out() - 1)
            piece.call = _bind(integrator, args, results)
            self.pieces.append(piece)
        # the torque on the grid, bound to the grid and the states' buffer
        self._xs = np.zeros((n, self.graph.nx))  # column-major (nx, n)
        self._tau = np.zeros((n, 2))
        self._tau_call = _bind(self.tau_map, [self.grid.copy(), self._xs], [self._tau])

    def initial_state(self, params: ArmParams) -> np.ndarray:
        x0 = dyn.static_equilibrium(np.asarray(self.scenario.trajectory.q0, float), params)
        return np.concatenate([x0, np.zeros(self.graph.nx - 8)])

    def run(self, params: ArmParams | None = None, torque: bool = False) -> CasadiRun:
        """Integrate over [0, t_end] with the true plant `params` (default: the
        scenario's); with `torque`, also the torque on the grid (one mapped call)."""
        params = self.scenario.plant.params() if params is None else params
        pvec = np.asarray(params.to_vector(), float)
        start = time.perf_counter()
        x = self.initial_state(params)
        xs = self._xs  # (n, nx)
        xs[0] = x
        stats = dict.fromkeys(STAT_KEYS, 0)
        for piece in self.pieces:
            piece.x0[:] = x
            piece.p[:N_PARAMS], piece.p[N_PARAMS:] = pvec, piece.tau_ext
            piece.call()
            xs[piece.index] = piece.xf[piece.keep]
            x = piece.xf[-1]
            st = piece.call.stats()
            for key in STAT_KEYS:
                stats[key] += int(st.get(key, 0))
        run = CasadiRun(self.grid, xs.T.copy(), stats, 0.0)
        if torque:
            self._tau_call()
            run.tau = self._tau.T.copy()
        run.wall_s = time.perf_counter() - start
        return run

    def result(self, run: CasadiRun, scenario: Scenario, params: ArmParams):
        """The run as the package's `SimResult` (for `analysis.evaluate`)."""
        from fjr_drake.sim.results import SimResult

        ok = bool(np.all(np.isfinite(run.x)))
        return SimResult(
            scenario, params, run.t, run.x[:8], self.reference(), run.tau, self.disturbance,
            wall_s=run.wall_s, ok=ok, error="" if ok else "non-finite state",
        )  # fmt: skip

    def reference(self) -> np.ndarray:
        """(10, N): the reference on the grid, from the graph (computed once)."""
        if not hasattr(self, "_ref"):
            ca = casadi()
            f = ca.Function("ref", [self.graph.t], [self.graph.ref]).map(self.grid.size)
            self._ref = f(self.grid[None, :]).full()
        return self._ref


# --------------------------------------------------------------------------- #
# A sweep: the samples of `fjr sweep`, in worker processes
# --------------------------------------------------------------------------- #

_WORKER: dict = {}


def _init_worker(config_json: str, mode: str, rtol: float, atol: float) -> None:
    import signal

    from fjr_drake.sim.diagram import load_gain

    # The pool ends its workers with SIGTERM; a forked worker inherits the handler by which
    # `fjr` turns SIGTERM into an interrupt, and would print a KeyboardInterrupt traceback.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    from fjr_drake.studies.sweep.config import SweepConfig

    config = SweepConfig.from_json(config_json)
    gain = load_gain(config.scenario) if config.controller != "baseline" else None
    _WORKER.update(config=config, loop=CasadiLoop(config.scenario, mode, rtol, atol, gain))


def _run_samples(ids: list[int]) -> list[dict]:
    """The rows of samples `ids`, the way `fjr sweep` makes them: the factors drawn from
    the sample's RandomGenerator, the run, `analysis.evaluate`, `sample_row`."""
    from fjr_drake.analysis.evaluate import evaluate
    from fjr_drake.sim.results import failure_text
    from fjr_drake.studies.sweep.config import (
        STATUS_FAILED,
        STATUS_OK,
        draw_factors,
        sample_seed,
    )
    from fjr_drake.studies.sweep.worker import sample_row

    config, loop = _WORKER["config"], _WORKER["loop"]
    rows = []
    for k in ids:
        start = time.perf_counter()
        factors = draw_factors(config, k)
        scenario = config.sample_scenario(k, factors)
        params = scenario.plant.params()
        steps = 0
        try:
            run = loop.run(params, torque=True)
            steps = run.stats["nsteps"]
            ev = evaluate(loop.result(run, scenario, params))
            status = STATUS_OK if ev["ok"] else STATUS_FAILED
            error, metrics = ev["error"], ev
        except RuntimeError as exc:  # CVODES gave up (a diverging sample): a result
            status, error, metrics = STATUS_FAILED, failure_text(exc), {}
        seed = sample_seed(config.seed, k)
        wall = time.perf_counter() - start
        rows.append(sample_row(config, k, seed, factors, status, error, metrics, wall))
        rows[-1]["cvodes_steps"] = steps
    return rows


def casadi_sweep(
    n_samples: int,
    config,
    workers: int = 2,
    mode: str = "compiled",
    rtol: float = LOOSE[0],
    atol: float = LOOSE[1],
    chunk: int = 16,
) -> dict:
    """Samples 0 .. n-1 of the sweep `config` (a `SweepConfig`) through CVODES, in a
    pool of `workers` forked processes, each with one `CasadiLoop` (the plant is a
    CasADi parameter); every row as `fjr sweep` makes it. Returns the rows and the
    throughput with and without the pool's start (fork, building the integrators)."""
    import multiprocessing

    if mode == "compiled":  # build the library once, before the workers load it
        CasadiLoop(config.scenario, mode, rtol, atol)
    start = time.perf_counter()
    context = multiprocessing.get_context("fork")
    args = (config.to_json(), mode, rtol, atol)
    with context.Pool(workers, _init_worker, args) as pool:
        pids = set(pool.map(_pid, [0.1] * workers, chunksize=1))  # every worker is up
        ready = time.perf_counter()
        ids = list(range(n_samples))
        parts = pool.map(_run_samples, [ids[i : i + chunk] for i in range(0, n_samples, chunk)], 1)
        done = time.perf_counter()
    rows = [row for part in parts for row in part]
    return {
        "rows": rows,
        "workers": workers,
        "processes_seen": len(pids),
        "startup_s": ready - start,
        "sweep_s": done - ready,
        "samples_per_s": n_samples / (done - start),
        "samples_per_s_without_startup": n_samples / (done - ready),
        "failed": sum(r["status"] != "ok" for r in rows),
    }


def _pid(delay: float) -> int:
    time.sleep(delay)
    return os.getpid()
