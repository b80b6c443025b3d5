"""The closed-loop diagram factory: one commented `Add...`/`Apply...` call per part.

    TrajectorySource(q_d .. d4q_d) --reference--> controller --tau--> FlexibleJointArm
    FlexibleJointArm --state--> controller
    TrajectorySource(disturbance) ----disturbance (link) / motor_disturbance--> FlexibleJointArm

`VectorLogSink`s at the scenario's fixed `log_period` record the state, the
reference, the torque and the disturbance. Each part is added by a function
that takes the builder and its configuration and returns the part (or the
port downstream parts connect to), in the manner of Drake's
`ApplySimulatorConfig`; `build_diagram` is the one factory, and
`sim.simulate` the one `simulate`.

With `realism.control_period` > 0 the controller is the discrete-time one a drive runs
(`systems.controllers.DiscreteController` over `laws.discrete`, `discrete_law`): it
samples the measured state and the reference at t_k = k T and holds its torque; two
more loggers then record, once per sample, the measurement and the reference it read.

Which H-infinity design a scenario uses is decided here, once
(`scenario_design`): its `design:` file, or the design stored in the package; the
improved law designs its own from its period rule (`improved_setup`, `load_gain`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    Saturation,
    TrajectorySource,
    VectorLogSink,
)

from fjr_drake.codegen.tape import compiler
from fjr_drake.errors import CompilerNotFound
from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.discrete import DiscreteLaw
from fjr_drake.laws.improved import ImprovedGains
from fjr_drake.laws.reference import REFERENCE_DERIVATIVES
from fjr_drake.model.dynamics import is_chain, n_joints
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.designs import improved_rule, scenario_design
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import make_disturbance, make_trajectory
from fjr_drake.systems.chain_plant import ChainArm
from fjr_drake.systems.controllers import (
    BacksteppingController,
    BaselineController,
    DiscreteController,
    ImprovedController,
)
from fjr_drake.systems.plant import FlexibleJointArm
from fjr_drake.systems.realism import EncoderQuantizer, SensorNoise

__all__ = [
    "AddController",
    "AddDisturbance",
    "AddLoggers",
    "AddPlant",
    "AddReference",
    "ApplyActuatorConfig",
    "ApplySensorConfig",
    "DiagramParts",
    "build_diagram",
    "discrete_law",
    "improved_setup",
    "load_gain",
    "make_controller",
    "scenario_design",
    "use_compiled",
]


@dataclass
class DiagramParts:
    """Handles to the parts of the closed-loop diagram."""

    diagram: Diagram
    plant: FlexibleJointArm
    controller: object
    reference: TrajectorySource
    disturbance: TrajectorySource
    # None without loggers (`build_diagram(..., loggers=False)`: the "steps" log of `sim.simulate`)
    state_log: VectorLogSink | None = None
    reference_log: VectorLogSink | None = None
    tau_log: VectorLogSink | None = None
    disturbance_log: VectorLogSink | None = None
    # a sampled controller's inputs, logged at its samples (else None)
    measured_log: VectorLogSink | None = None
    sampled_reference_log: VectorLogSink | None = None


def improved_setup(scenario: Scenario) -> tuple[HinfGain, ImprovedGains]:
    """(gain, numbers) of the improved law: the period rule (`design.period`) applied to
    the scenario's `improved` constants, its `realism.control_period` (0: continuous) and
    its arm (`scenario.designs.improved_rule`)."""
    gains, design = improved_rule(scenario)
    return HinfGain.from_design(design), gains


def load_gain(scenario: Scenario) -> HinfGain:
    """What the scenario's controller needs from its H-infinity design: the improved law's
    own (`improved_setup`), else the backstepping laws' (`scenario_design`)."""
    if scenario.controller == "improved":
        return improved_setup(scenario)[0]
    return HinfGain.from_design(scenario_design(scenario))


def use_compiled(scenario: Scenario) -> bool:
    """Whether the run evaluates the equations through the compiled C functions."""
    if scenario.engine == "python":
        return False
    if scenario.engine == "fused":
        return True
    if compiler() is None:
        if scenario.engine == "compiled":
            raise CompilerNotFound("engine 'compiled'")
        return False
    return True


def discrete_law(scenario: Scenario, nominal: ArmParams | None = None, gain=None) -> DiscreteLaw:
    """The scenario's controller as the discrete-time law of a drive (`laws.discrete`):
    its law, nominal model, constants and gain, sampled as `realism` says."""
    nominal = scenario.nominal if nominal is None else nominal
    if scenario.controller == "improved":
        rule_gain, constants = improved_setup(scenario)
        gain = rule_gain if gain is None else gain
    elif scenario.controller == "baseline":
        constants, gain = scenario.baseline, None
    else:
        constants = scenario.backstepping
        gain = load_gain(scenario) if gain is None else gain
    return DiscreteLaw(scenario.controller, nominal, constants, gain, scenario.realism.sampling())


def make_controller(scenario: Scenario, nominal: ArmParams | None = None, gain=None, step=None):
    """The scenario's controller, on the nominal model (controllers never see the true plant):
    the scenario's arm unless `nominal` is given. A sampled scenario's is the discrete-time
    controller; `step` then chooses how its step is evaluated (`DiscreteController`;
    None: compiled when the scenario's engine is)."""
    nominal = scenario.nominal if nominal is None else nominal
    compiled = use_compiled(scenario)
    if scenario.realism.sampled:
        if step is None:
            step = "compiled" if compiled else "python"
        return DiscreteController(discrete_law(scenario, nominal, gain), step)
    if scenario.controller == "improved":
        rule_gain, gains = improved_setup(scenario)
        # the paper's design only gives it the same performance output "z" as the others
        paper = HinfGain.from_design(scenario_design(scenario))
        return ImprovedController(
            nominal, rule_gain if gain is None else gain, gains, compiled, paper,
            scenario.backstepping.lam,
        )  # fmt: skip
    gain = load_gain(scenario) if gain is None else gain
    if scenario.controller == "baseline":
        # the design's gain only gives the baseline the same performance output "z"
        lam = scenario.backstepping.lam
        return BaselineController(nominal, scenario.baseline, compiled, gain, lam)
    return BacksteppingController(
        nominal, gain, scenario.backstepping, compiled=compiled, law=scenario.controller
    )


def AddPlant(builder: DiagramBuilder, scenario: Scenario, params):
    """The true plant `params`, at rest at the static equilibrium of the trajectory's q0:
    the paper arm's LeafSystem (`FlexibleJointArm`, its closed forms), or for an arm of n
    joints the diagram of MultibodyPlant links and linear motors (`ChainArm`)."""
    q0 = np.asarray(scenario.trajectory.q0, float)
    if is_chain(params):
        return builder.AddNamedSystem("plant", ChainArm(params, q0=q0))
    plant = FlexibleJointArm(params, q0=q0, compiled=use_compiled(scenario))
    return builder.AddNamedSystem("plant", plant)


def AddController(builder: DiagramBuilder, scenario: Scenario, gain: HinfGain | None, step=None):
    """The scenario's controller (`make_controller`), named "controller"."""
    return builder.AddNamedSystem("controller", make_controller(scenario, gain=gain, step=step))


def AddReference(builder: DiagramBuilder, scenario: Scenario) -> TrajectorySource:
    """q_d and its derivatives 1 to 4 (the laws' 10-vector), from the trajectory spec."""
    source = TrajectorySource(
        make_trajectory(scenario.trajectory, scenario.t_end),
        output_derivative_order=REFERENCE_DERIVATIVES,
    )
    return builder.AddNamedSystem("reference", source)


def AddDisturbance(builder: DiagramBuilder, scenario: Scenario) -> TrajectorySource:
    """The external torque of the disturbance spec, a zero-order hold."""
    n = n_joints(scenario.nominal)
    source = TrajectorySource(make_disturbance(scenario.disturbance, scenario.t_end, n))
    return builder.AddNamedSystem("disturbance", source)


def ApplySensorConfig(realism: RealismSpec, scenario: Scenario, builder: DiagramBuilder, state):
    """state -> (+ seeded noise) -> (encoder quantisation); returns the measured port.

    Nothing is added when the sensors are ideal (the port is returned as is)."""
    measured = state
    if realism.noisy:
        noise = builder.AddNamedSystem(
            "sensor_noise",
            SensorNoise(
                realism.noise_std(measured.size() // 4),
                realism.control_period,
                scenario.t_end,
                scenario.seed,
            ),
        )
        noisy = builder.AddNamedSystem("add_noise", Adder(2, measured.size()))
        builder.Connect(measured, noisy.get_input_port(0))
        builder.Connect(noise.get_output_port(), noisy.get_input_port(1))
        measured = noisy.get_output_port()
    if realism.encoder_resolution > 0.0:
        encoder = builder.AddNamedSystem(
            "encoder", EncoderQuantizer(realism.encoder_resolution, measured.size())
        )
        builder.Connect(measured, encoder.get_input_port())
        measured = encoder.get_output_port()
    return measured


def ApplyActuatorConfig(realism: RealismSpec, builder: DiagramBuilder, tau):
    """tau -> (saturation); returns the port of the torque the plant receives.

    A sampled controller holds its own output (`DiscreteController`), so no hold is
    added; the saturation is the actuator's, memoryless. Nothing is added for an
    unlimited actuator."""
    applied = tau
    if realism.limited:
        limit = np.asarray(realism.torque_limit, float)
        saturation = builder.AddNamedSystem("saturation", Saturation(-limit, limit))
        builder.Connect(applied, saturation.get_input_port())
        applied = saturation.get_output_port()
    return applied


def AddLoggers(
    builder: DiagramBuilder, period: float, periods: dict | None = None, **ports
) -> dict[str, VectorLogSink]:
    """One `VectorLogSink` per named port, at the fixed `period` (or `periods[name]`);
    keys `{name}_log`."""
    sinks = {}
    for name, port in ports.items():
        every = (periods or {}).get(name, period)
        sink = builder.AddNamedSystem(f"{name}_log", VectorLogSink(port.size(), every))
        builder.Connect(port, sink.get_input_port())
        sinks[f"{name}_log"] = sink
    return sinks


def build_diagram(
    scenario: Scenario,
    gain: HinfGain | None = None,
    params: ArmParams | None = None,
    loggers: bool = True,
    step=None,
) -> DiagramParts:
    """Build the closed loop of `scenario` (plant = perturbed params, controller = nominal).

    `params` overrides the true plant's parameters (Monte Carlo samples).
    `scenario.realism` inserts the sensor models between the plant's state and the
    controller, and the saturation and the sample-and-hold between the controller's
    torque and the plant; the "tau" log then records the torque the plant receives
    (a continuous improved law's motor observer reads it too, on its "applied_tau" input).
    A sampled scenario's controller is discrete (`make_controller`; `step` as there).
    `loggers=False` adds no logger (the "steps" log of `sim.simulate`)."""
    builder = DiagramBuilder()
    # The true plant: the scenario's perturbed arm, unless a sample overrides it.
    plant = AddPlant(builder, scenario, scenario.plant_params() if params is None else params)
    # The controller, on the nominal model.
    controller = AddController(builder, scenario, gain, step)
    # The desired trajectory with its derivatives 1 to 4, and the external torque.
    reference = AddReference(builder, scenario)
    disturbance = AddDisturbance(builder, scenario)
    # Sensors: plant.state -> noise -> encoder -> controller.state.
    measured = ApplySensorConfig(scenario.realism, scenario, builder, plant.GetOutputPort("state"))
    builder.Connect(measured, controller.GetInputPort("state"))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    # Actuators: controller.tau (held, when sampled) -> saturation -> plant.tau.
    realism = scenario.realism
    applied = ApplyActuatorConfig(realism, builder, controller.GetOutputPort("tau"))
    builder.Connect(applied, plant.GetInputPort("tau"))
    if scenario.controller == "improved" and realism.limited and not realism.sampled:
        # a continuous law's motor observer integrates the torque the motor receives
        builder.Connect(applied, controller.GetInputPort("applied_tau"))
    # The external torque, on the link side (13), the motor side (14) or both; a diagram
    # plant (n joints) has its other side fed zeros (its inputs must be connected).
    for side, name in (
        (scenario.disturbance.on_link, "disturbance"),
        (scenario.disturbance.on_motor, "motor_disturbance"),
    ):
        if side:
            builder.Connect(disturbance.get_output_port(), plant.GetInputPort(name))
        elif isinstance(plant, ChainArm):
            zero = builder.AddNamedSystem(f"no_{name}", ConstantVectorSource(np.zeros(plant.n)))
            builder.Connect(zero.get_output_port(), plant.GetInputPort(name))
    # Uniform logs: the true state, the reference, the torque the plant receives, the
    # disturbance. A sampled controller's torque is logged once per control period: a
    # logger at t_k sees the value held over [t_k-1, t_k), before the update at t_k
    # (`sim.simulate.collect` puts each on its period). Its inputs are logged at the
    # samples too: what the update at t_k reads. No loggers for the "steps" log of
    # `sim.simulate`, which reads the integrator's steps.
    logs = {}
    if loggers:
        sampled = {}
        if realism.sampled:
            sampled = dict(measured=measured, sampled_reference=reference.get_output_port())
        every = realism.control_period
        logs = AddLoggers(
            builder,
            scenario.effective_log_period,
            dict.fromkeys(("tau", *sampled), every) if realism.sampled else None,
            state=plant.GetOutputPort("state"),
            reference=reference.get_output_port(),
            tau=applied,
            disturbance=disturbance.get_output_port(),
            **sampled,
        )
    diagram = builder.Build()
    diagram.set_name(f"fjr_{scenario.label}")
    return DiagramParts(diagram, plant, controller, reference, disturbance, **logs)
