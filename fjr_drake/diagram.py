"""The closed-loop diagram factory and `simulate` (STYLE.md item 4).

    TrajectorySource(q_d .. d4q_d) --reference--> controller --tau--> FlexibleJointArm
    FlexibleJointArm --state--> controller
    TrajectorySource(disturbance) ----------------disturbance--> FlexibleJointArm

`VectorLogSink`s at the scenario's fixed `log_period` record the state, the
reference, the torque and the disturbance. Scripts and the CLI are thin layers
over `build_diagram` and `simulate`; nobody copies the simulation loop.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import TrajectorySource, VectorLogSink

from fjr_drake import dynamics as dyn
from fjr_drake.controllers.backstepping import BacksteppingController, HinfGain
from fjr_drake.controllers.baseline import BaselineController
from fjr_drake.disturbance import make_disturbance
from fjr_drake.params import ArmParams
from fjr_drake.plant import FlexibleJointArm
from fjr_drake.scenario import Scenario
from fjr_drake.trajectory import REFERENCE_DERIVATIVES, make_trajectory


@dataclass
class DiagramParts:
    """Handles to the parts of the closed-loop diagram."""

    diagram: Diagram
    plant: FlexibleJointArm
    controller: object
    reference: TrajectorySource
    disturbance: TrajectorySource
    state_log: VectorLogSink
    reference_log: VectorLogSink
    tau_log: VectorLogSink
    disturbance_log: VectorLogSink


def load_gain(scenario: Scenario) -> HinfGain:
    """The H-infinity gain: the scenario's design file, or the one stored in the package."""
    from fjr_drake import lmi

    design = lmi.LmiDesign.load(scenario.design) if scenario.design else lmi.default_design()
    return HinfGain.from_design(design)


def make_controller(scenario: Scenario, nominal: ArmParams | None = None, gain=None):
    """The scenario's controller, on the nominal model (controllers never see the true plant)."""
    nominal = ArmParams() if nominal is None else nominal
    if scenario.controller == "baseline":
        return BaselineController(nominal, scenario.baseline)
    gain = load_gain(scenario) if gain is None else gain
    return BacksteppingController(nominal, gain, scenario.backstepping)


def build_diagram(scenario: Scenario, gain: HinfGain | None = None) -> DiagramParts:
    """Build the closed loop of `scenario` (plant = perturbed params, controller = nominal)."""
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", FlexibleJointArm(scenario.plant.params()))
    controller = builder.AddNamedSystem("controller", make_controller(scenario, gain=gain))
    reference = builder.AddNamedSystem(
        "reference",
        TrajectorySource(
            make_trajectory(scenario.trajectory, scenario.t_end),
            output_derivative_order=REFERENCE_DERIVATIVES,
        ),
    )
    disturbance = builder.AddNamedSystem(
        "disturbance", TrajectorySource(make_disturbance(scenario.disturbance, scenario.t_end))
    )
    builder.Connect(plant.GetOutputPort("state"), controller.GetInputPort("state"))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    builder.Connect(controller.GetOutputPort("tau"), plant.GetInputPort("tau"))
    builder.Connect(disturbance.get_output_port(), plant.GetInputPort("disturbance"))

    def log(name, port):
        sink = builder.AddNamedSystem(name, VectorLogSink(port.size(), scenario.log_period))
        builder.Connect(port, sink.get_input_port())
        return sink

    parts = dict(
        state_log=log("state_log", plant.GetOutputPort("state")),
        reference_log=log("reference_log", reference.get_output_port()),
        tau_log=log("tau_log", controller.GetOutputPort("tau")),
        disturbance_log=log("disturbance_log", disturbance.get_output_port()),
    )
    diagram = builder.Build()
    diagram.set_name(f"fjr_{scenario.label}")
    return DiagramParts(diagram, plant, controller, reference, disturbance, **parts)


@dataclass
class SimResult:
    """Logs of one run (uniform `log_period` samples), NOTES.md state order."""

    scenario: Scenario
    params: ArmParams  # the true plant
    t: np.ndarray  # (N,)
    x: np.ndarray  # (8, N)
    reference: np.ndarray  # (10, N): q_d, dq_d, ddq_d, d3q_d, d4q_d
    tau: np.ndarray  # (2, N)
    disturbance: np.ndarray  # (2, N)
    wall_s: float
    ok: bool = True
    error: str = ""

    @property
    def q(self) -> np.ndarray:
        return self.x[0:2]

    @property
    def q_desired(self) -> np.ndarray:
        return self.reference[0:2]

    def save_npz(self, path: str | Path) -> Path:
        """`t`, `x`, `q_desired`, `tau`, `disturbance`, `reference` and a `params` JSON string."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            t=self.t,
            x=self.x,
            q_desired=self.q_desired,
            tau=self.tau,
            disturbance=self.disturbance,
            reference=self.reference,
            params=json.dumps(
                {
                    "plant": self.params.to_dict(),
                    "scenario": asdict(self.scenario.plant),
                    "label": self.scenario.label,
                    "controller": self.scenario.controller,
                    "variant": self.scenario.backstepping.variant,
                }
            ),
        )
        return path


def simulate(scenario: Scenario, gain: HinfGain | None = None) -> SimResult:
    """Run `scenario` and return its logs. A run that fails (diverges) returns ok=False
    with the logs up to the failure, so sweeps can record it."""
    parts = build_diagram(scenario, gain=gain)
    simulator = Simulator(parts.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    true_params = scenario.plant.params()
    q0 = np.asarray(scenario.trajectory.q0, float)
    parts.plant.set_state(
        parts.plant.GetMyMutableContextFromRoot(context), dyn.static_equilibrium(q0, true_params)
    )
    start = time.perf_counter()
    ok, error = True, ""
    plant_ctx = parts.plant.GetMyContextFromRoot(context)

    def monitor(root_context):
        # Stop a diverging run early instead of letting the integrator crawl.
        x = plant_ctx.get_continuous_state_vector().CopyToVector()
        if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > scenario.divergence_bound:
            stop_reason.append(f"diverged at t = {root_context.get_time():.4f} s")
        elif time.perf_counter() - start > scenario.max_wall_s:
            stop_reason.append(f"wall-clock budget of {scenario.max_wall_s:g} s spent")
        else:
            return EventStatus.Succeeded()
        return EventStatus.ReachedTermination(parts.plant, stop_reason[-1])

    stop_reason: list[str] = []
    simulator.set_monitor(monitor)
    try:
        simulator.Initialize()
        simulator.AdvanceTo(scenario.t_end)
    except RuntimeError as exc:
        stop_reason.append(str(exc).strip().splitlines()[-1][:300])
    if stop_reason:
        ok, error = False, stop_reason[-1]
    wall = time.perf_counter() - start

    def data(sink):
        return sink.GetLog(sink.GetMyContextFromRoot(context))

    state = data(parts.state_log)
    n = state.num_samples()
    logs = [
        data(s).data()[:, :n] for s in (parts.reference_log, parts.tau_log, parts.disturbance_log)
    ]
    x = state.data()
    if ok and not np.all(np.isfinite(x)):
        ok, error = False, "non-finite state"
    return SimResult(
        scenario, true_params, state.sample_times(), x, *logs, wall_s=wall, ok=ok, error=error
    )
