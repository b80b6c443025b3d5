"""`simulate(scenario)`: the one way to run a scenario, whatever the engine.

`make_simulator` builds the modular diagram (`sim.diagram.build_diagram`) and a
configured Drake `Simulator` with the divergence monitor; `advance` runs it to
the scenario's end, recording a failure instead of raising; `collect` reads
the logs into a `SimResult`. The sweeps use these three with Drake's
`RandomSimulation`; `simulate` chains them, or hands `engine: fused` to the
batched engine (`sim.batched`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.batched import simulate_batch
from fjr_drake.sim.diagram import DiagramParts, build_diagram
from fjr_drake.sim.results import DivergenceMonitor, SimResult, failure_text

__all__ = ["PreparedRun", "advance", "collect", "make_simulator", "simulate"]


@dataclass
class PreparedRun:
    """A simulator ready to advance, with the handles needed to read its logs."""

    scenario: Scenario
    params: ArmParams
    simulator: Simulator
    parts: DiagramParts
    monitor: DivergenceMonitor

    @property
    def stop_reasons(self) -> list[str]:
        return self.monitor.reasons

    def start(self) -> None:
        """Start the wall-clock budget (and the run's timer)."""
        self.monitor.start()


def make_simulator(
    scenario: Scenario, gain: HinfGain | None = None, params: ArmParams | None = None
) -> PreparedRun:
    """A configured Simulator of `scenario`; `params` overrides the true plant (sweeps).

    All initial values are the systems' defaults (the plant starts at the
    static equilibrium of q0), so Drake's `SetRandomContext`, which
    `RandomSimulation` calls after the factory, leaves the run unchanged.
    """
    parts = build_diagram(scenario, gain=gain, params=params)
    # with its own context: Simulator(diagram) alone costs ~9 ms more (measured)
    simulator = Simulator(parts.diagram, parts.diagram.CreateDefaultContext())
    ApplySimulatorConfig(scenario.simulator, simulator)
    plant = parts.plant
    # Stop a diverging run early instead of letting the integrator crawl.
    monitor = DivergenceMonitor(
        lambda root: plant.GetMyContextFromRoot(root).get_continuous_state_vector().CopyToVector(),
        scenario.divergence_bound,
        scenario.max_wall_s,
        plant,
    )
    simulator.set_monitor(monitor)
    return PreparedRun(scenario, plant.params, simulator, parts, monitor)


def advance(run: PreparedRun) -> None:
    """Initialize and advance to the scenario's end; failures are recorded, not raised."""
    run.start()
    try:
        run.simulator.Initialize()
        run.simulator.AdvanceTo(run.scenario.t_end)
    except RuntimeError as exc:
        run.stop_reasons.append(failure_text(exc))


def collect(run: PreparedRun, context=None) -> SimResult:
    """The logs of an advanced run as a SimResult."""
    context = run.simulator.get_context() if context is None else context
    wall = time.perf_counter() - run.monitor.started
    parts = run.parts

    def data(sink):
        return sink.GetLog(sink.GetMyContextFromRoot(context))

    state = data(parts.state_log)
    n = state.num_samples()
    logs = [
        data(s).data()[:, :n] for s in (parts.reference_log, parts.tau_log, parts.disturbance_log)
    ]
    x = state.data()
    ok, error = (False, run.stop_reasons[-1]) if run.stop_reasons else (True, "")
    if ok and not np.all(np.isfinite(x)):
        ok, error = False, "non-finite state"
    return SimResult(
        run.scenario, run.params, state.sample_times(), x, *logs, wall_s=wall, ok=ok, error=error
    )


def simulate(
    scenario: Scenario, gain: HinfGain | None = None, params: ArmParams | None = None
) -> SimResult:
    """Run `scenario` and return its logs.

    A run that fails (diverges) returns ok=False with the logs up to the
    failure, so sweeps can record it. `params` overrides the scenario's true
    plant; `gain` the H-infinity gain of its design.
    """
    if scenario.engine == "fused":
        true_params = scenario.plant.params() if params is None else params
        return simulate_batch(scenario, [true_params], gain=gain).result(0)
    run = make_simulator(scenario, gain=gain, params=params)
    advance(run)
    return collect(run)
