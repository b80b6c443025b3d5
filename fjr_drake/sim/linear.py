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
from fjr_drake.laws.reference import reference_size
from fjr_drake.model.dynamics import is_chain
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import TrajectorySpec
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.simulate import advance, make_simulator
from fjr_drake.systems.chain_plant import ChainArm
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
    pose: tuple[float, ...]
    residual: float  # |dx/dt| at x0: how close the operating point is to an equilibrium


def closed_loop_at_rest(scenario: Scenario, pose, gain: HinfGain | None = None) -> Diagram:
    """Plant (the scenario's true plant) + controller + constant reference at `pose`;
    input "w" (link-side torque, N m), output "z"."""
    gain = load_gain(scenario) if gain is None else gain
    pose = np.asarray(pose, float)
    nominal = scenario.nominal
    n = pose.size
    builder = DiagramBuilder()
    if is_chain(nominal):  # its exported motor-side input must be connected: zero
        plant = builder.AddNamedSystem("plant", ChainArm(scenario.plant_params(), q0=pose))
        zero = builder.AddNamedSystem("no_motor_torque", ConstantVectorSource(np.zeros(n)))
        builder.Connect(zero.get_output_port(), plant.GetInputPort("motor_disturbance"))
    else:
        plant = builder.AddNamedSystem("plant", FlexibleJointArm(scenario.plant_params(), q0=pose))
    lam = scenario.backstepping.lam
    if scenario.controller == "baseline":
        law = BaselineController(nominal, scenario.baseline, False, gain, lam)
    else:
        law = BacksteppingController(
            nominal, gain, scenario.backstepping, False, scenario.controller
        )
    controller = builder.AddNamedSystem("controller", law)
    reference = np.concatenate([pose, np.zeros(reference_size(n) - n)])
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
    n = pose.size
    diagram.get_input_port(0).FixValue(context, np.zeros(n))
    diagram.GetSubsystemByName("plant").GetMyMutableContextFromRoot(context).SetContinuousState(
        x_plant
    )
    if x_controller.size:
        diagram.GetSubsystemByName("controller").GetMyMutableContextFromRoot(
            context
        ).SetContinuousState(x_controller)
    derivatives = diagram.EvalTimeDerivatives(context).CopyToVector()
    if is_chain(scenario.nominal):
        A, B, C, D = central_differences(diagram, context)
        return LinearModel(
            A, B, C, D, context.get_continuous_state_vector().CopyToVector(),
            tuple(float(v) for v in pose), float(np.max(np.abs(derivatives))),
        )  # fmt: skip
    # The settled state is an equilibrium to `residual` (reported), not to a set tolerance.
    linear = Linearize(diagram, context, equilibrium_check_tolerance=math.inf)
    if not all(np.all(np.isfinite(m)) for m in (linear.A(), linear.B(), linear.C(), linear.D())):
        # The robust terms hold Euclidean norms, whose derivative AutoDiff cannot take at
        # 0 (it gives 0 * nan = nan); there they multiply factors that vanish at rest
        # (e2 / (|e2| + eps2)), so the Jacobian exists. Take it a hair off the kink.
        plant = diagram.GetSubsystemByName("plant").GetMyMutableContextFromRoot(context)
        motors = np.tile(np.repeat([0.0, 1.0], n), 2)  # theta and dtheta
        plant.SetContinuousState(x_plant + KINK_OFFSET * motors)
        linear = Linearize(diagram, context, equilibrium_check_tolerance=math.inf)
    return LinearModel(
        linear.A(),
        linear.B(),
        linear.C(),
        linear.D(),
        context.get_continuous_state_vector().CopyToVector(),
        tuple(float(v) for v in pose),
        float(np.max(np.abs(derivatives))),
    )


#: The step of `central_differences` (relative above 1): the proposed law's robust term
#: e2 / (|e2| + eps2) has a kink in |e2| at rest, which a difference sees as an error
#: growing like h |de2/dx| / eps2 (measured on the paper's arm against `Linearize`: 0.3 %
#: at h = 1e-6, 3e-5 at 1e-8: tests/sim/test_linear.py).
DIFFERENCE_STEP = 1e-8


def central_differences(diagram: Diagram, context) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of the loop `diagram` (input 0 "w", output 0 "z") about `context`, by
    central differences of its derivative and output. For an arm of n joints: its plant,
    MultibodyPlant links in a Python-built diagram (`systems.chain_plant.ChainArm`), does
    not convert to AutoDiffXd, which Drake's `Linearize` needs."""
    x0 = context.get_continuous_state_vector().CopyToVector()
    w_port, z_port = diagram.get_input_port(0), diagram.get_output_port(0)
    w0 = np.zeros(w_port.size())
    probe = context.Clone()

    def f(x, w):
        probe.SetContinuousState(x)
        w_port.FixValue(probe, w)
        xdot = diagram.EvalTimeDerivatives(probe).CopyToVector()
        return xdot, z_port.Eval(probe).copy()

    def columns(which: int):
        """d(xdot)/d(which) and dz/d(which): which 0, the state; 1, the input w."""
        point = (x0, w0)[which]
        cols_dx, cols_z = [], []
        for i in range(point.size):
            h = DIFFERENCE_STEP * max(1.0, abs(point[i]))
            sides = []
            for sign in (1.0, -1.0):
                moved = [x0, w0]
                moved[which] = point.copy()
                moved[which][i] += sign * h
                sides.append(f(*moved))
            cols_dx.append((sides[0][0] - sides[1][0]) / (2 * h))
            cols_z.append((sides[0][1] - sides[1][1]) / (2 * h))
        return np.array(cols_dx).T, np.array(cols_z).T

    A, C = columns(0)
    B, D = columns(1)
    return A, B, C, D
