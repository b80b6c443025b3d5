"""The closed loop at rest at a pose, and its linearisation by Drake's `Linearize`.

`closed_loop_at_rest` wires the plant and the scenario's controller (both in
Python, so that they convert to AutoDiffXd) to a constant reference at the pose,
with the plant's link-side disturbance exported as the input "w" and the
controller's performance output z = H s + D u_r as the output "z".
`linearize_at_rest` settles that loop (a law with no model term, such as III.C
as written, does not rest exactly on the reference) and hands the settled state
to `Linearize`: the linear model from w to z about that equilibrium. The
disturbance input and the realism models are left out: the continuous loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize

from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.reference import REFERENCE_SIZE
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import TrajectorySpec
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.simulate import advance, make_simulator
from fjr_drake.systems.controllers import BacksteppingController, BaselineController
from fjr_drake.systems.plant import FlexibleJointArm

__all__ = ["LinearModel", "closed_loop_at_rest", "linearize_at_rest"]

#: rad (rad/s) by which the motor angles and speeds are moved off a point where a norm of
#: the robust terms is zero, when AutoDiff cannot differentiate it there.
KINK_OFFSET = 1e-9
#: s of settling before the linearisation: the slowest closed-loop mode of the laws at
#: rest decays faster than 3 rad/s (the baseline's integral corner is 5 rad/s).
SETTLE_S = 3.0


@dataclass(frozen=True)
class LinearModel:
    """dx/dt = A x + B w, z = C x + D w about the settled state `x0` at `pose`."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x0: np.ndarray
    pose: tuple[float, float]
    residual: float  # |dx/dt| at x0: how close the operating point is to an equilibrium


def closed_loop_at_rest(scenario: Scenario, pose, gain: HinfGain | None = None) -> Diagram:
    """Plant (the scenario's true plant) + controller + constant reference at `pose`;
    input "w" (link-side torque, N m), output "z"."""
    gain = load_gain(scenario) if gain is None else gain
    pose = np.asarray(pose, float)
    nominal = scenario.nominal
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", FlexibleJointArm(scenario.plant_params(), q0=pose))
    lam = scenario.backstepping.lam
    if scenario.controller == "baseline":
        law = BaselineController(nominal, scenario.baseline, False, gain, lam)
    else:
        law = BacksteppingController(
            nominal, gain, scenario.backstepping, False, scenario.controller
        )
    controller = builder.AddNamedSystem("controller", law)
    reference = np.concatenate([pose, np.zeros(REFERENCE_SIZE - 2)])
    source = builder.AddNamedSystem("reference", ConstantVectorSource(reference))
    builder.Connect(plant.GetOutputPort("state"), controller.GetInputPort("state"))
    builder.Connect(source.get_output_port(), controller.GetInputPort("reference"))
    builder.Connect(controller.GetOutputPort("tau"), plant.GetInputPort("tau"))
    builder.ExportInput(plant.GetInputPort("disturbance"), "w")
    builder.ExportOutput(controller.GetOutputPort("z"), "z")
    return builder.Build()


def linearize_at_rest(scenario: Scenario, pose, gain: HinfGain | None = None) -> LinearModel:
    """The linear model of `closed_loop_at_rest` about the state it settles to.

    The loop is first run at rest for SETTLE_S with `simulate` (the scenario's
    integrator, divergence monitor and wall-clock budget); a loop that does not
    settle raises ValueError saying so. Its final state, with the controller's own
    state, is the operating point handed to `Linearize`."""
    gain = load_gain(scenario) if gain is None else gain
    pose = np.asarray(pose, float)
    rest = TrajectorySpec(q0=list(pose), qf=list(pose), duration=1.0)
    settle = replace(
        scenario,
        trajectory=rest,
        disturbance=replace(scenario.disturbance, shape="none"),
        t_end=SETTLE_S,
        engine="python" if scenario.engine == "fused" else scenario.engine,
        realism=RealismSpec(),
    )
    run = make_simulator(settle, gain=gain)
    advance(run)
    if run.stop_reasons:
        raise ValueError(
            f"the loop does not settle at rest at q = {list(pose)}: {run.stop_reasons[-1]}"
        )
    root = run.simulator.get_context()
    x_plant = (
        run.parts.plant.GetMyContextFromRoot(root).get_continuous_state_vector().CopyToVector()
    )
    controller_context = run.parts.controller.GetMyContextFromRoot(root)
    x_controller = controller_context.get_continuous_state_vector().CopyToVector()
    diagram = closed_loop_at_rest(scenario, pose, gain)
    context = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(context, np.zeros(2))
    diagram.GetSubsystemByName("plant").GetMyMutableContextFromRoot(context).SetContinuousState(
        x_plant
    )
    if x_controller.size:
        diagram.GetSubsystemByName("controller").GetMyMutableContextFromRoot(
            context
        ).SetContinuousState(x_controller)
    derivatives = diagram.EvalTimeDerivatives(context).CopyToVector()
    # The settled state is an equilibrium to `residual` (reported), not to a set tolerance.
    linear = Linearize(diagram, context, equilibrium_check_tolerance=math.inf)
    if not all(np.all(np.isfinite(m)) for m in (linear.A(), linear.B(), linear.C(), linear.D())):
        # The robust terms hold Euclidean norms, whose derivative AutoDiff cannot take at
        # 0 (it gives 0 * nan = nan); there they multiply factors that vanish at rest
        # (e2 / (|e2| + eps2)), so the Jacobian exists. Take it a hair off the kink.
        plant = diagram.GetSubsystemByName("plant").GetMyMutableContextFromRoot(context)
        plant.SetContinuousState(x_plant + KINK_OFFSET * np.array([0, 0, 1, 1, 0, 0, 1, 1]))
        linear = Linearize(diagram, context, equilibrium_check_tolerance=math.inf)
    return LinearModel(
        linear.A(),
        linear.B(),
        linear.C(),
        linear.D(),
        context.get_continuous_state_vector().CopyToVector(),
        (float(pose[0]), float(pose[1])),
        float(np.max(np.abs(derivatives))),
    )
