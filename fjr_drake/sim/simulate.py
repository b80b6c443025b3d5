"""`simulate(scenario)`: the one way to run a scenario, whatever the engine.

`make_simulator` builds the modular diagram (`sim.diagram.build_diagram`) and a
configured Drake `Simulator` with the divergence monitor; `advance` runs it to
the scenario's end, recording a failure instead of raising; `collect` reads
the logs into a `SimResult`.

How the modular diagram is logged (`LOG_MODES`): "periodic" (the default, and
the golden record's), one `VectorLogSink` per signal at the scenario's
`log_period`, which stops the integrator at every sample (4,000 stops in 4 s);
or "steps", no logger: the divergence monitor, which runs after every step
anyway, records the diagram's continuous state there; the run is advanced
edge to edge of the disturbance, and afterwards the states are a cubic
Hermite interpolation of the step ends on the same grid (the derivatives,
and then the torque on the grid, from the compiled closed loop,
`codegen.functions.loop_function`). "steps" takes fewer steps and so gives
other numbers (within the integration tolerance); it needs the compiled
equations and models no realism. (Drake's own dense output was measured
slower: it took as many steps as "periodic" and twice its evaluations,
docs/performance.md.) The sweeps use these three with Drake's
`RandomSimulation`; `simulate` chains them, or hands `engine: fused` to the
batched engine (`sim.batched`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from fjr_drake.codegen.functions import loop_function
from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.reference import REFERENCE_DERIVATIVES
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.realism import sample_index
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import make_disturbance, make_trajectory
from fjr_drake.sim.arm import resolve_scenario
from fjr_drake.sim.batched import simulate_batch
from fjr_drake.sim.diagram import DiagramParts, build_diagram, use_compiled
from fjr_drake.sim.results import DivergenceMonitor, SimResult, failure_text

__all__ = ["LOG_MODES", "PreparedRun", "advance", "collect", "make_simulator", "simulate"]

#: How the modular diagram is logged (module docstring). "periodic" stays the default:
#: "steps" is within 1e-5 rad of RK5 (7.3e-7 rad) but its interpolated states move the
#: torque's total variation, a recorded metric, by up to 5.7e-3 relative (proposed, nominal
#: plant: 125.25 against 124.54, RK5 1e-10 123.89), past the 1e-3 a re-record may move.
LOG_MODES = ("periodic", "steps")


@dataclass
class PreparedRun:
    """A simulator ready to advance, with the handles needed to read its logs."""

    scenario: Scenario
    params: ArmParams
    simulator: Simulator
    parts: DiagramParts
    monitor: DivergenceMonitor
    log: str = "periodic"

    @property
    def stop_reasons(self) -> list[str]:
        return self.monitor.reasons

    def start(self) -> None:
        """Start the wall-clock budget (and the run's timer)."""
        self.monitor.start()


def make_simulator(
    scenario: Scenario,
    gain: HinfGain | None = None,
    params: ArmParams | None = None,
    log: str = "periodic",
    step=None,
) -> PreparedRun:
    """A configured Simulator of `scenario`; `params` overrides the true plant (sweeps).

    All initial values are the systems' defaults (the plant starts at the
    static equilibrium of q0), so Drake's `SetRandomContext`, which
    `RandomSimulation` calls after the factory, leaves the run unchanged.
    """
    if log not in LOG_MODES:
        raise ValueError(f"log must be one of {LOG_MODES}, got {log!r}")
    scenario = resolve_scenario(scenario)  # its arm's parameters, constants and design
    if log == "steps" and (scenario.realism.enabled or not use_compiled(scenario)):
        raise ValueError("log 'steps' needs the compiled equations and models no realism")
    parts = build_diagram(scenario, gain=gain, params=params, loggers=log == "periodic", step=step)
    # with its own context: Simulator(diagram) alone costs ~9 ms more (measured)
    simulator = Simulator(parts.diagram, parts.diagram.CreateDefaultContext())
    ApplySimulatorConfig(scenario.simulator, simulator)
    plant = parts.plant
    # Stop a diverging run early instead of letting the integrator crawl; with log
    # "steps", it also records the diagram's continuous state after every step.
    # (the state through the plant's "state" port: one pydrake call where the context's
    # vector and its copy are two; the monitor runs after every step)
    monitor = DivergenceMonitor(
        lambda root: plant.state_port.Eval(plant.GetMyContextFromRoot(root)),
        scenario.divergence_bound,
        scenario.max_wall_s,
        plant,
    )
    simulator.set_monitor(monitor)
    return PreparedRun(scenario, plant.params, simulator, parts, monitor, log)


def advance(run: PreparedRun) -> None:
    """Initialize and advance to the scenario's end; failures are recorded, not raised."""
    run.start()
    try:
        run.simulator.Initialize()
        if run.log == "periodic":
            run.simulator.AdvanceTo(run.scenario.t_end)
            return
        start = run.simulator.get_context()
        run.monitor.record = [
            (start.get_time(), start.get_continuous_state_vector().CopyToVector())
        ]
        sc = run.scenario
        for stop in [*sc.disturbance.edges(sc.t_end), sc.t_end]:  # no step across an edge
            status = run.simulator.AdvanceTo(stop)
            if run.stop_reasons or status.reason() != status.ReturnReason.kReachedBoundaryTime:
                break
    except RuntimeError as exc:
        run.stop_reasons.append(failure_text(exc))


def collect(run: PreparedRun, context=None) -> SimResult:
    """The logs of an advanced run as a SimResult."""
    context = run.simulator.get_context() if context is None else context
    wall = time.perf_counter() - run.monitor.started
    parts = run.parts
    if run.log == "steps":
        return _collect_steps(run, context, wall)

    def data(sink):
        return sink.GetLog(sink.GetMyContextFromRoot(context))

    state = data(parts.state_log)
    n = state.num_samples()
    t = state.sample_times()
    reference, disturbance = (
        data(s).data()[:, :n] for s in (parts.reference_log, parts.disturbance_log)
    )
    tau_log = data(parts.tau_log)
    tau = tau_log.data()
    realism = run.scenario.realism
    samples = None
    if realism.sampled:
        # The log at t_k+1 holds the torque applied over [t_k, t_k+1) (logged before the
        # update at t_k+1; the one at t_0 is the first sample's, set at initialization).
        # The torque applied at t is the one of its period [t_k, t_k+1); at t_end, the
        # last period's.
        k = np.array([sample_index(ti, realism.control_period) for ti in t])
        tau = tau[:, np.minimum(k + 1, tau.shape[1] - 1)]
        samples = _samples(parts, data, tau_log.data())
    else:
        tau = tau[:, :n]
    x = state.data()
    ok, error = (False, run.stop_reasons[-1]) if run.stop_reasons else (True, "")
    if ok and not np.all(np.isfinite(x)):
        ok, error = False, "non-finite state"
    return SimResult(
        run.scenario, run.params, t, x, reference, tau, disturbance, wall_s=wall, ok=ok,
        error=error, samples=samples,
    )  # fmt: skip


def _samples(parts: DiagramParts, data, held) -> dict:
    """What a sampled controller read and wrote at each of its samples t_k: the measured
    state y_k and the reference r_k it read, and the torque u_k it held over [t_k, t_k+1)
    (`SimResult.samples`); the last logged sample, whose torque was never computed, is
    left out."""
    measured = data(parts.measured_log)
    count = min(measured.num_samples(), held.shape[1]) - 1
    return {
        "t": measured.sample_times()[:count].copy(),
        "y": measured.data()[:, :count].copy(),
        "reference": data(parts.sampled_reference_log).data()[:, :count].copy(),
        "u": held[:, 1 : count + 1].copy(),
    }


def _collect_steps(run: PreparedRun, context, wall: float) -> SimResult:
    """The step ends recorded by the monitor, interpolated onto the log grid (cubic
    Hermite); the reference, disturbance and torque evaluated there."""
    sc = run.scenario
    times = np.array([t for t, _ in run.monitor.record])
    states = np.array([x for _, x in run.monitor.record])
    times, first = np.unique(times, return_index=True)  # an edge may be recorded twice
    states = states[first]
    reached = context.get_time()
    grid = np.arange(int(np.floor(reached / sc.log_period + 1e-9)) + 1) * sc.log_period
    trajectory = make_trajectory(sc.trajectory, sc.t_end)
    disturbance = make_disturbance(sc.disturbance, sc.t_end)
    controller = run.parts.controller
    if sc.controller == "baseline":
        constants, gain = sc.baseline, None
    elif sc.controller == "improved":
        constants, gain = controller.gains, controller.gain
    else:
        constants, gain = sc.backstepping, controller.gain
    loop = loop_function(sc.controller, sc.nominal, constants, gain)
    params = np.asarray(run.params.to_vector(), float)
    width = states.shape[1]  # the plant's 8, then the controller's own state (if any)

    def evaluate_loop(t, x, dist_times):
        rows = np.column_stack(
            [
                x,
                _reference(trajectory, t).T,
                sc.disturbance.sides(disturbance.vector_values(dist_times)).T,
                np.tile(params, (t.size, 1)),
            ]
        )
        return loop.batch(rows)

    if times.size > 1:
        mid = 0.5 * (times[:-1] + times[1:])  # each step on its own disturbance piece
        f0 = evaluate_loop(times[:-1], states[:-1], mid)[:, :width]
        f1 = evaluate_loop(times[1:], states[1:], mid)[:, :width]
        k = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, times.size - 2)
        h = (times[k + 1] - times[k])[:, None]
        th = (grid - times[k])[:, None] / h
        x = (
            (2 * th**3 - 3 * th**2 + 1) * states[k]
            + (th**3 - 2 * th**2 + th) * h * f0[k]
            + (-2 * th**3 + 3 * th**2) * states[k + 1]
            + (th**3 - th**2) * h * f1[k]
        )
    else:
        x = np.tile(states[-1], (grid.size, 1))
    ref = _reference(trajectory, grid)
    dist = disturbance.vector_values(grid)
    tau = evaluate_loop(grid, x, grid)[:, width:].T
    ok, error = (False, run.stop_reasons[-1]) if run.stop_reasons else (True, "")
    if ok and not np.all(np.isfinite(x)):
        ok, error = False, "non-finite state"
    return SimResult(
        sc, run.params, grid, x[:, :8].T.copy(), ref, tau, dist, wall_s=wall, ok=ok, error=error
    )


def _reference(trajectory, t) -> np.ndarray:
    return np.vstack(
        [trajectory.vector_values(t)]
        + [trajectory.derivative(k).vector_values(t) for k in range(1, REFERENCE_DERIVATIVES + 1)]
    )


def simulate(
    scenario: Scenario,
    gain: HinfGain | None = None,
    params: ArmParams | None = None,
    log: str = "periodic",
    step=None,
) -> SimResult:
    """Run `scenario` and return its logs.

    A run that fails (diverges) returns ok=False with the logs up to the
    failure, so sweeps can record it. `params` overrides the scenario's true
    plant; `gain` the H-infinity gain of its design; `log` how the modular diagram
    is logged (`LOG_MODES`; the fused engine logs its own way). `step` is how a sampled
    controller's step is evaluated (`systems.controllers.DiscreteController`: "python",
    "compiled", or exported C loaded by `codegen.export.load_exported`: software in the
    loop).
    """
    scenario = resolve_scenario(scenario)  # its arm's parameters, constants and design
    if scenario.engine == "fused":
        true_params = scenario.plant_params() if params is None else params
        return simulate_batch(scenario, [true_params], gain=gain).result(0)
    run = make_simulator(scenario, gain=gain, params=params, log=log, step=step)
    advance(run)
    return collect(run)
