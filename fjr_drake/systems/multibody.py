"""An independent model of the same two links as a Drake MultibodyPlant.

It is built in code from `ArmParams` (two revolute joints in the vertical x-z
plane, gravity along -z) and is used to cross-check the hand-written M, C dq
and G of `model.dynamics` (which only describe the rigid link side; the joint
flexibility lives in the LeafSystem). The joint axis is -y, so that a positive
angle turns +x towards +z (counter-clockwise as drawn in the x-z plane), and
q = 0 is horizontal, as in the package's convention (docs/paper.md).
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Cylinder
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
    default_model_instance,
)

from fjr_drake.model.params import ArmParams

__all__ = [
    "JOINT_AXIS",
    "add_arm_links",
    "add_arm_visuals",
    "make_multibody_plant",
    "multibody_terms",
]

JOINT_AXIS = np.array([0.0, -1.0, 0.0])


def add_arm_links(plant: MultibodyPlant, params: ArmParams, model_instance=None, parent_frame=None):
    """Add the two links and joints to `plant` (in `model_instance`, default: the
    plant's default instance), the shoulder on `parent_frame` (default: the world
    frame); returns (body1, body2, joint1, joint2)."""
    if model_instance is None:
        model_instance = default_model_instance()
    if parent_frame is None:
        parent_frame = plant.world_frame()
    bodies = []
    for name, mass, com, inertia in (
        ("link1", params.m1, params.lc1, params.I1),
        ("link2", params.m2, params.lc2, params.I2),
    ):
        spatial = SpatialInertia.MakeFromCentralInertia(
            mass=mass,
            p_PScm_E=np.array([com, 0.0, 0.0]),
            I_SScm_E=RotationalInertia(inertia, inertia, inertia),
        )
        bodies.append(plant.AddRigidBody(name, model_instance, spatial))
    joint1 = plant.AddJoint(
        RevoluteJoint("joint1", parent_frame, bodies[0].body_frame(), JOINT_AXIS)
    )
    elbow = plant.AddFrame(
        FixedOffsetFrame("elbow", bodies[0].body_frame(), RigidTransform([params.l1, 0.0, 0.0]))
    )
    joint2 = plant.AddJoint(RevoluteJoint("joint2", elbow, bodies[1].body_frame(), JOINT_AXIS))
    return bodies[0], bodies[1], joint1, joint2


def add_arm_visuals(
    plant: MultibodyPlant, bodies, params: ArmParams, rgba, width: float = 0.04, y: float = 0.0
) -> None:
    """Visual geometry for the links `bodies` (a box per link along its x axis, from
    the joint to the next, and a cylinder on the joint axis), for a SceneGraph
    registered with `plant`; `rgba` is one colour per link, `width` (m) the bars'
    thickness, `y` (m) an offset along the joint axis (to draw one arm in front of
    another). Visual only: no collision geometry, and the inertias are untouched."""
    axis = RotationMatrix.MakeXRotation(np.pi / 2)  # a cylinder's z along the joint axis
    for k, (body, length) in enumerate(zip(bodies, (params.l1, params.l2), strict=True)):
        colour = np.asarray(rgba[k], float)
        plant.RegisterVisualGeometry(
            body,
            RigidTransform([length / 2.0, y, 0.0]),
            Box(length, width, width),
            f"{body.name()}_bar",
            colour,
        )
        plant.RegisterVisualGeometry(
            body,
            RigidTransform(axis, [0.0, y, 0.0]),
            Cylinder(0.8 * width, 1.5 * width),
            f"{body.name()}_joint",
            colour,
        )


def make_multibody_plant(params: ArmParams | None = None) -> MultibodyPlant:
    """A finalized continuous-time MultibodyPlant of the rigid two-link arm."""
    params = ArmParams() if params is None else params
    plant = MultibodyPlant(time_step=0.0)
    add_arm_links(plant, params)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.g])
    plant.Finalize()
    return plant


def multibody_terms(plant: MultibodyPlant, context, q, dq):
    """(M, C dq, G) from MultibodyPlant, in the sign convention of equation (13).

    MultibodyPlant writes M vdot + C(q, v) v = tau_g + tau, so CalcBiasTerm is
    C dq and G = -CalcGravityGeneralizedForces.
    """
    plant.SetPositions(context, np.asarray(q, dtype=float))
    plant.SetVelocities(context, np.asarray(dq, dtype=float))
    mass = plant.CalcMassMatrix(context)
    bias = plant.CalcBiasTerm(context)
    grav = -plant.CalcGravityGeneralizedForces(context)
    return mass, bias, grav
