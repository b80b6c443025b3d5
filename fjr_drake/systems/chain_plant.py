"""The flexible-joint arm of n joints as a Drake diagram: MultibodyPlant links, linear motors.

    M(q) ddq + C(q, dq) dq + G(q) = K (theta - q) + tau_ext        (13), the links
    J ddtheta + B dtheta + K (theta - q) = tau + tau_m               (14), the motors

The links are a continuous-time `MultibodyPlant` built from the arm's `ChainParams` (one
rigid body per link with its mass, centre of mass and inertia, one revolute joint per
joint on a fixed offset frame, the arm's gravity): Drake's own C++ computes (13). The
motors and springs need no Python either: the motors are a `LinearSystem` with state
[theta, dtheta] and input [tau, tau_m, q, dq] (the spring's reaction K q), and the spring
torque K (theta - q) + tau_ext that drives the links is a `MatrixGain`. A last
`MatrixGain` orders the state as the package does, x = [q, theta, dq, dtheta].

Ports (the names of `systems.plant.FlexibleJointArm`, so the diagram factory wires either):
input "tau", "disturbance" (tau_ext, link side), "motor_disturbance" (tau_m); output
"state". Unlike the paper arm's LeafSystem, whose optional inputs count as zero when
unconnected, a diagram's exported inputs must be connected (`sim.diagram` connects zeros).
The default state is at rest at the static equilibrium of q0, theta = q0 + K^-1 G(q0).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
)
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LinearSystem, MatrixGain, Multiplexer

from fjr_drake.model import dynamics
from fjr_drake.model.chain import ChainParams

__all__ = ["ChainArm", "add_chain_links"]


def add_chain_links(plant: MultibodyPlant, params: ChainParams, prefix: str = "") -> list:
    """Add the arm's links and revolute joints to `plant` (on its world frame); returns the
    joints, base to tip. The link frames are the chain's (`model.chain`)."""
    parent = plant.world_frame()
    joints = []
    for i, j in enumerate(params.structure.joints):
        inertia = params.inertia[i]
        spatial = SpatialInertia.MakeFromCentralInertia(
            float(params.mass[i]),
            params.com[i],
            RotationalInertia(
                inertia[0, 0], inertia[1, 1], inertia[2, 2],
                inertia[0, 1], inertia[0, 2], inertia[1, 2],
            ),
        )  # fmt: skip
        body = plant.AddRigidBody(f"{prefix}link_{i + 1}", spatial)
        frame = plant.AddFrame(
            FixedOffsetFrame(
                f"{prefix}{j.name}_frame",
                parent,
                RigidTransform(RotationMatrix(j.rotation), j.origin),
            )
        )
        joints.append(
            plant.AddJoint(RevoluteJoint(f"{prefix}{j.name}", frame, body.body_frame(), j.axis))
        )
        parent = body.body_frame()
    plant.mutable_gravity_field().set_gravity_vector(params.structure.gravity)
    return joints


class ChainArm(Diagram):
    """(13)-(14) for an arm of n joints (module docstring); `params` is the true plant."""

    def __init__(self, params: ChainParams, q0=None) -> None:
        super().__init__()
        n = params.n
        self.params = params
        self.n = n
        self.q0 = np.zeros(n) if q0 is None else np.asarray(q0, float)
        builder = DiagramBuilder()
        plant = builder.AddNamedSystem("links", MultibodyPlant(time_step=0.0))
        self.joints = add_chain_links(plant, params)
        plant.Finalize()
        self.links = plant
        k = np.asarray(params.stiffness, float)
        J = np.asarray(params.motor_inertia, float)
        b = np.asarray(params.damping, float)
        K, E, Z = np.diag(k), np.eye(n), np.zeros((n, n))
        Ji = np.diag(1.0 / J)
        # motors: d/dt [theta, dtheta] = A [theta, dtheta] + B [tau, tau_m, q, dq]
        A = np.block([[Z, E], [-Ji @ K, -Ji @ np.diag(b)]])
        B = np.block([[Z, Z, Z, Z], [Ji, Ji, Ji @ K, Z]])
        motors = builder.AddNamedSystem(
            "motors", LinearSystem(A, B, np.eye(2 * n), np.zeros((2 * n, 4 * n)))
        )
        self.motors = motors
        motor_in = builder.AddNamedSystem("motor_inputs", Multiplexer([n, n, 2 * n]))
        builder.Connect(motor_in.get_output_port(), motors.get_input_port())
        builder.Connect(plant.get_state_output_port(), motor_in.get_input_port(2))
        # the links' spring torque K (theta - q) + tau_ext, from [theta, dtheta, q, dq, tau_ext]
        spring_in = builder.AddNamedSystem("spring_inputs", Multiplexer([2 * n, 2 * n, n]))
        spring = builder.AddNamedSystem("spring", MatrixGain(np.hstack([K, Z, -K, Z, E])))
        builder.Connect(motors.get_output_port(), spring_in.get_input_port(0))
        builder.Connect(plant.get_state_output_port(), spring_in.get_input_port(1))
        builder.Connect(spring_in.get_output_port(), spring.get_input_port())
        builder.Connect(spring.get_output_port(), plant.get_applied_generalized_force_input_port())
        # the state in the package's order: [q, dq, theta, dtheta] -> [q, theta, dq, dtheta]
        order = np.concatenate(
            [np.arange(n), 2 * n + np.arange(n), n + np.arange(n), 3 * n + np.arange(n)]
        )
        state_in = builder.AddNamedSystem("state_inputs", Multiplexer([2 * n, 2 * n]))
        state = builder.AddNamedSystem("state", MatrixGain(np.eye(4 * n)[order]))
        builder.Connect(plant.get_state_output_port(), state_in.get_input_port(0))
        builder.Connect(motors.get_output_port(), state_in.get_input_port(1))
        builder.Connect(state_in.get_output_port(), state.get_input_port())
        builder.ExportInput(motor_in.get_input_port(0), "tau")
        builder.ExportInput(spring_in.get_input_port(2), "disturbance")
        builder.ExportInput(motor_in.get_input_port(1), "motor_disturbance")
        builder.ExportOutput(state.get_output_port(), "state")
        builder.BuildInto(self)
        self.state_port = self.GetOutputPort("state")  # as the planar plant names it
        # at rest at the static equilibrium of q0
        x0 = dynamics.static_equilibrium(self.q0, params)
        for joint, value in zip(self.joints, self.q0, strict=True):
            joint.set_default_angle(float(value))
        motors.configure_default_state(np.concatenate([x0[n : 2 * n], np.zeros(n)]))

    def set_state(self, context, x) -> None:
        """Write the package's state x = [q, theta, dq, dtheta] into a context of this diagram."""
        n = self.n
        x = np.asarray(x, float)
        links = self.GetMutableSubsystemContext(self.links, context)
        self.links.SetPositionsAndVelocities(links, np.concatenate([x[:n], x[2 * n : 3 * n]]))
        motors = self.GetMutableSubsystemContext(self.motors, context)
        motors.SetContinuousState(np.concatenate([x[n : 2 * n], x[3 * n :]]))
