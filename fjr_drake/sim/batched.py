"""The batched engine: N plants under one controller in one Drake simulation.

`simulate_batch` runs N arms in one of two ways, and returns a `BatchResult`;
`simulate(scenario)` with `engine: fused` is its one-arm case:

- "stepped" (the default): `systems.fused.SteppedArmLoop`, the loop advanced by
  compiled code in a periodic discrete update, each arm with its own
  error-controlled steps, logged by a `VectorLogSink` once per period. An arm's
  numbers do not depend on the batch, and an arm that diverges fails alone.
- "continuous": `systems.fused.FusedArmLoop`, one continuous system integrated
  by Drake's integrator (the scenario's `simulator:` config), wired to the same
  trajectory and disturbance sources as the modular diagram; the arms share the
  step sizes, and one diverging arm stops the batch. The batched sweeps of
  `--engine batched` use it.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import TrajectorySource, VectorLogSink

from fjr_drake.codegen.stepper import disturbance_on
from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.reference import REFERENCE_DERIVATIVES, reference_size
from fjr_drake.model.dynamics import n_joints
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import make_disturbance, make_trajectory
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.results import BatchResult, DivergenceMonitor, failure_text
from fjr_drake.systems.fused import FusedArmLoop, SteppedArmLoop, StepperSettings

__all__ = ["BATCH_METHODS", "DENSE_LOG_MAX_STATES", "simulate_batch"]

#: How `simulate_batch` advances the arms (module docstring).
BATCH_METHODS = ("stepped", "continuous")


#: Above this many state entries the log uses a VectorLogSink, not dense output:
#: Drake's dense output stores a matrix of Polynomial objects per step, whose
#: cost grows with the state size (measured: 100 arms 3.9 s dense, 1.7 s sink).
DENSE_LOG_MAX_STATES = 40


def simulate_batch(
    scenario: Scenario,
    params: list[ArmParams],
    gain: HinfGain | None = None,
    method: str = "stepped",
    settings: StepperSettings | None = None,
) -> BatchResult:
    """Simulate N plants (one per parameter set) under the scenario's controller.

    `method` is one of `BATCH_METHODS` (module docstring); `settings` are the
    stepped method's tolerances (`StepperSettings`)."""
    if method not in BATCH_METHODS:
        raise ValueError(f"method must be one of {BATCH_METHODS}, got {method!r}")
    if scenario.realism.enabled:
        raise ValueError(
            "the fused/batched engine models no sampling, saturation or sensors: "
            "run realism scenarios with engine auto, compiled or python (sweep --engine drake)"
        )
    if scenario.controller != "baseline" and gain is None:
        gain = load_gain(scenario)
    if method == "stepped":
        return _simulate_stepped(scenario, list(params), gain, settings)
    return _simulate_continuous(scenario, list(params), gain)


def _simulate_stepped(scenario, params, gain, settings) -> BatchResult:
    """The arms advanced by `SteppedArmLoop`; the log blocks read back onto the grid."""
    builder = DiagramBuilder()
    loop = builder.AddNamedSystem("arms", SteppedArmLoop(scenario, params, gain, settings))
    diagram = builder.Build()
    # (with its own context: Simulator(diagram) alone costs ~9 ms more, measured)
    simulator = Simulator(diagram, diagram.CreateDefaultContext())
    n = len(params)
    start = time.perf_counter()
    budget = scenario.max_wall_s * n  # the per-run budget times the number of arms
    stopped: list[str] = []

    def monitor(root_context):
        if time.perf_counter() - start > budget:
            stopped.append(f"wall-clock budget of {budget:g} s spent")
            return EventStatus.ReachedTermination(loop, stopped[-1])
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    context = simulator.get_mutable_context()
    try:
        simulator.Initialize()
        simulator.AdvanceTo(scenario.t_end)
    except RuntimeError as exc:
        stopped.append(failure_text(exc))
    reached = context.get_time()
    lp = scenario.log_period
    count = int(np.floor(reached / lp + 1e-9)) + 1
    grid, ref, dist = _signals_on_grid(loop, count, lp)
    samples = loop.recorded[:, :, :count]
    samples[:, :, loop.filled :] = np.nan  # none recorded there (a run stopped early)
    loop_context = loop.GetMyContextFromRoot(context)
    integrators = loop.integrator_states(loop_context)
    t_arm, x_end, tau_end = loop.final_sample(loop_context, integrators)
    done = np.abs(t_arm - grid[-1]) <= 1e-9 * lp
    nx = 4 * loop.joints
    if count > loop.filled:  # the last sample: each arm's state where its integration ended
        samples[done, :nx, -1] = x_end[done]
        samples[done, nx:, -1] = tau_end[done]
    failures = []
    for t_fail, x in zip(loop.failure_times(loop_context, integrators), x_end, strict=True):
        if np.isnan(t_fail):
            failures.append("")
        elif np.abs(x).max() <= scenario.divergence_bound:  # False for a NaN state
            failures.append(f"step size underflow at t = {t_fail:.4f} s")
        else:
            failures.append(f"diverged at t = {t_fail:.4f} s")
    wall = time.perf_counter() - start
    halted = stopped[-1] if stopped else ""
    reason = halted or next((f for f in failures if f), "")
    # arm-major, each signal contiguous in time (the log's own layout: views, no copy;
    # `evaluate` on time-strided views was 20 % slower, measured)
    x, tau = samples[:, :nx], samples[:, nx:]
    return BatchResult(
        scenario, params, grid, x, tau, ref, dist,
        wall_s=wall, ok=not reason, error=reason, failures=failures, stopped=halted,
    )  # fmt: skip


_SIGNALS: dict = {}
#: Grids of signals kept (a sweep's runs share one; a handful of scenarios per process).
_SIGNALS_KEPT = 8


def _signals_on_grid(loop: SteppedArmLoop, count: int, lp: float):
    """(grid, reference, disturbance) of `loop` on the grid k lp, k < count: the signals
    the compiled loop saw, computed once per trajectory, disturbance and grid (0.3 ms a
    run, measured) and shared, read-only, by the results (a copy cost 0.18 ms a run)."""
    key = (loop.traj.tobytes(), loop.breaks.tobytes(), loop.ext.tobytes(), count, lp)
    if key not in _SIGNALS:
        if len(_SIGNALS) >= _SIGNALS_KEPT:
            _SIGNALS.pop(next(iter(_SIGNALS)))
        grid = np.arange(count) * lp
        ref = loop.stepper.reference(loop.traj, grid)
        dist = np.ascontiguousarray(disturbance_on(loop.breaks, loop.ext, grid))
        for a in (grid, ref, dist):
            a.flags.writeable = False
        _SIGNALS[key] = (grid, ref, dist)
    return _SIGNALS[key]


def _reference_on(trajectory, grid) -> np.ndarray:
    """(5q, T): q_d and its derivatives 1 to 4 on the grid."""
    return np.vstack(
        [trajectory.vector_values(grid)]
        + [
            trajectory.derivative(k).vector_values(grid)
            for k in range(1, REFERENCE_DERIVATIVES + 1)
        ]
    )


def _simulate_continuous(scenario, params, gain) -> BatchResult:
    """The arms as one continuous `FusedArmLoop` under Drake's integrator.

    For a few arms the log is Drake's dense output of the integrator
    (`StartDenseIntegration`), resampled on the scenario's uniform `log_period`
    grid: a `VectorLogSink` with a publish period stops the integrator at every
    sample (4,000 stops in 4 s), which caps the step at 1 ms although the error
    control allows ~1.6 ms (the scenario's `max_step_size` still applies). For
    larger batches a `VectorLogSink` is cheaper (`DENSE_LOG_MAX_STATES`). The
    run is advanced to each disturbance edge in turn so that no step straddles
    a discontinuity. The torque, reference and disturbance are evaluated on the
    grid from the same functions afterwards.
    """
    builder = DiagramBuilder()
    loop = builder.AddNamedSystem("arms", FusedArmLoop(scenario, list(params), gain))
    trajectory = make_trajectory(scenario.trajectory, scenario.t_end)
    disturbance_traj = make_disturbance(
        scenario.disturbance, scenario.t_end, n_joints(scenario.nominal)
    )
    reference = builder.AddNamedSystem(
        "reference", TrajectorySource(trajectory, output_derivative_order=REFERENCE_DERIVATIVES)
    )
    disturbance = builder.AddNamedSystem("disturbance", TrajectorySource(disturbance_traj))
    builder.Connect(reference.get_output_port(), loop.reference_port)
    builder.Connect(disturbance.get_output_port(), loop.disturbance_port)
    use_dense = loop.full_state_port.size() <= DENSE_LOG_MAX_STATES
    sink = None
    if not use_dense:
        sink = builder.AddNamedSystem(
            "state_log", VectorLogSink(loop.full_state_port.size(), scenario.log_period)
        )
        builder.Connect(loop.full_state_port, sink.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    start = time.perf_counter()
    n = len(params)
    loop_context = loop.GetMyContextFromRoot(simulator.get_context())
    # The budget of a batch is the per-run budget times the number of arms.
    monitor = DivergenceMonitor(
        lambda _: loop_context.get_continuous_state_vector().CopyToVector(),
        scenario.divergence_bound,
        scenario.max_wall_s * n,
        loop,
    )
    reasons = monitor.reasons
    simulator.set_monitor(monitor)
    monitor.start()
    integrator = simulator.get_mutable_integrator()
    stops = scenario.disturbance.edges(scenario.t_end)
    reached = 0.0
    try:
        simulator.Initialize()
        if use_dense:
            integrator.StartDenseIntegration()
        for stop in [*stops, scenario.t_end]:
            status = simulator.AdvanceTo(stop)
            reached = simulator.get_context().get_time()
            if reasons or status.reason() != status.ReturnReason.kReachedBoundaryTime:
                break
    except RuntimeError as exc:
        reasons.append(failure_text(exc))
    if use_dense:
        dense = integrator.StopDenseIntegration()
        count = int(np.floor(reached / scenario.log_period + 1e-9)) + 1
        grid = np.arange(count) * scenario.log_period
        if dense is not None and dense.get_number_of_segments() > 0:
            states = dense.vector_values(np.minimum(grid, dense.end_time()))
        else:
            x_now = loop_context.get_continuous_state_vector().CopyToVector()
            states = np.tile(x_now[:, None], count)
    else:
        log = sink.GetLog(sink.GetMyContextFromRoot(simulator.get_context()))
        grid, states = log.sample_times(), log.data()
        count = grid.size
    ref = _reference_on(trajectory, grid)
    dist = disturbance_traj.vector_values(grid)
    width, q = loop.width, loop.joints
    r = width + reference_size(q)
    rows = np.zeros((count * n, loop.function.n_in))
    s = states.reshape(n, width, count)
    rows[:, :width] = s.transpose(2, 0, 1).reshape(-1, width)
    rows[:, width:r] = np.repeat(ref.T, n, axis=0)
    ext = scenario.disturbance.sides(dist).T  # (count, 2q): the link and motor sides
    rows[:, r : r + 2 * q] = np.repeat(ext, n, axis=0)
    rows[:, r + 2 * q :] = np.tile(np.array([p.to_vector() for p in params]), (count, 1))
    tau = loop.function.batch(rows)[:, width:].reshape(count, n, q).transpose(1, 2, 0)
    wall = time.perf_counter() - start
    return BatchResult(
        scenario, list(params), grid, s[:, : 4 * q, :], tau, ref, dist,
        wall_s=wall, ok=not reasons, error=reasons[-1] if reasons else "",
    )  # fmt: skip
