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
from pydrake.systems.primitives import Adder, Saturation, TrajectorySource, VectorLogSink

from fjr_drake.controllers.backstepping import BacksteppingController, HinfGain
from fjr_drake.controllers.baseline import BaselineController
from fjr_drake.disturbance import make_disturbance
from fjr_drake.params import ArmParams
from fjr_drake.plant import FlexibleJointArm
from fjr_drake.realism import EncoderQuantizer, SampleAndHold, SensorNoise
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


def use_compiled(scenario: Scenario) -> bool:
    """Whether the run evaluates the equations through the compiled C functions."""
    if scenario.engine == "python":
        return False
    if scenario.engine == "fused":
        return True
    from fjr_drake.codegen import compiler

    if compiler() is None:
        if scenario.engine == "compiled":
            raise RuntimeError("engine 'compiled' needs a C compiler (set CC); use engine: python")
        return False
    return True


def make_controller(scenario: Scenario, nominal: ArmParams | None = None, gain=None):
    """The scenario's controller, on the nominal model (controllers never see the true plant)."""
    nominal = ArmParams() if nominal is None else nominal
    compiled = use_compiled(scenario)
    if scenario.controller == "baseline":
        return BaselineController(nominal, scenario.baseline, compiled=compiled)
    gain = load_gain(scenario) if gain is None else gain
    return BacksteppingController(nominal, gain, scenario.backstepping, compiled=compiled)


def build_diagram(
    scenario: Scenario, gain: HinfGain | None = None, params: ArmParams | None = None
) -> DiagramParts:
    """Build the closed loop of `scenario` (plant = perturbed params, controller = nominal).

    `params` overrides the true plant's parameters (Monte Carlo samples).
    `scenario.realism` inserts the sensor models between the plant's state and
    the controller, and the sample-and-hold and the saturation between the
    controller's torque and the plant (fjr_drake.realism); the "tau" log then
    records the torque the plant receives."""
    builder = DiagramBuilder()
    true_params = scenario.plant.params() if params is None else params
    plant = builder.AddNamedSystem(
        "plant",
        FlexibleJointArm(
            true_params,
            q0=np.asarray(scenario.trajectory.q0, float),
            compiled=use_compiled(scenario),
        ),
    )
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
    realism = scenario.realism
    # Sensor chain (fjr_drake.realism; nothing is added when it is off):
    # state -> + noise -> encoder quantisation -> controller.
    measured = plant.GetOutputPort("state")
    if realism.noisy:
        noise = builder.AddNamedSystem(
            "sensor_noise",
            SensorNoise(realism.noise_std(), realism.control_period, scenario.t_end, scenario.seed),
        )
        noisy = builder.AddNamedSystem("add_noise", Adder(2, measured.size()))
        builder.Connect(measured, noisy.get_input_port(0))
        builder.Connect(noise.get_output_port(), noisy.get_input_port(1))
        measured = noisy.get_output_port()
    if realism.encoder_resolution > 0.0:
        encoder = builder.AddNamedSystem("encoder", EncoderQuantizer(realism.encoder_resolution))
        builder.Connect(measured, encoder.get_input_port())
        measured = encoder.get_output_port()
    builder.Connect(measured, controller.GetInputPort("state"))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    # Actuator chain: controller.tau -> sample and hold -> saturation -> plant.tau.
    applied = controller.GetOutputPort("tau")
    if realism.sampled:
        hold = builder.AddNamedSystem("hold", SampleAndHold(realism.control_period, 2))
        builder.Connect(applied, hold.get_input_port())
        applied = hold.get_output_port()
    if realism.limited:
        limit = np.asarray(realism.torque_limit, float)
        saturation = builder.AddNamedSystem("saturation", Saturation(-limit, limit))
        builder.Connect(applied, saturation.get_input_port())
        applied = saturation.get_output_port()
    builder.Connect(applied, plant.GetInputPort("tau"))
    builder.Connect(disturbance.get_output_port(), plant.GetInputPort("disturbance"))

    def log(name, port):
        sink = builder.AddNamedSystem(name, VectorLogSink(port.size(), scenario.log_period))
        builder.Connect(port, sink.get_input_port())
        return sink

    parts = dict(
        state_log=log("state_log", plant.GetOutputPort("state")),
        reference_log=log("reference_log", reference.get_output_port()),
        # the torque the plant receives (after the hold and the saturation)
        tau_log=log("tau_log", applied),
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


@dataclass
class PreparedRun:
    """A simulator ready to advance, with the handles needed to read its logs."""

    scenario: Scenario
    params: ArmParams
    simulator: Simulator
    parts: DiagramParts
    stop_reasons: list
    start: float = 0.0


def make_simulator(
    scenario: Scenario, gain: HinfGain | None = None, params: ArmParams | None = None
) -> PreparedRun:
    """A configured Simulator of `scenario`; `params` overrides the true plant (sweeps).

    All initial values are the systems' defaults (the plant starts at the
    static equilibrium of q0), so Drake's `SetRandomContext`, which
    `RandomSimulation` calls after the factory, leaves the run unchanged.
    """
    parts = build_diagram(scenario, gain=gain, params=params)
    simulator = Simulator(parts.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    run = PreparedRun(scenario, parts.plant.params, simulator, parts, [])

    def monitor(root_context):
        # Stop a diverging run early instead of letting the integrator crawl.
        x = parts.plant.GetMyContextFromRoot(root_context).get_continuous_state_vector()
        x = x.CopyToVector()
        if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > scenario.divergence_bound:
            run.stop_reasons.append(f"diverged at t = {root_context.get_time():.4f} s")
        elif time.perf_counter() - run.start > scenario.max_wall_s:
            run.stop_reasons.append(f"wall-clock budget of {scenario.max_wall_s:g} s spent")
        else:
            return EventStatus.Succeeded()
        return EventStatus.ReachedTermination(parts.plant, run.stop_reasons[-1])

    simulator.set_monitor(monitor)
    return run


def advance(run: PreparedRun) -> None:
    """Initialize and advance to the scenario's end; failures are recorded, not raised."""
    run.start = time.perf_counter()
    try:
        run.simulator.Initialize()
        run.simulator.AdvanceTo(run.scenario.t_end)
    except RuntimeError as exc:
        run.stop_reasons.append(str(exc).strip().splitlines()[-1][:300])


def collect(run: PreparedRun, context=None) -> SimResult:
    """The logs of an advanced run as a SimResult."""
    context = run.simulator.get_context() if context is None else context
    wall = time.perf_counter() - run.start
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
    """Run `scenario` and return its logs. A run that fails (diverges) returns ok=False
    with the logs up to the failure, so sweeps can record it. `params` overrides
    the scenario's true plant."""
    if scenario.engine == "fused":
        from fjr_drake.fused import simulate_batch

        true_params = scenario.plant.params() if params is None else params
        return simulate_batch(scenario, [true_params], gain=gain).result(0)
    run = make_simulator(scenario, gain=gain, params=params)
    advance(run)
    return collect(run)
