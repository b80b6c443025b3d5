"""Chains the model tests share: the paper's arm as a chain, and random serial arms built
twice from the same numbers, as `ChainParams` and as a Drake MultibodyPlant."""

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

from fjr_drake.model.chain import ChainJoint, ChainParams, ChainStructure
from fjr_drake.model.params import ArmParams


def paper_arm_chain(p: ArmParams | None = None) -> ChainParams:
    """The paper's planar arm as a chain: joints about z, links along x, gravity along -y
    (q = 0 horizontal, counter-clockwise positive, as in docs/paper.md)."""
    p = ArmParams() if p is None else p
    z = np.array([0.0, 0.0, 1.0])
    joints = (
        ChainJoint("joint1", np.eye(3), np.zeros(3), z),
        ChainJoint("joint2", np.eye(3), np.array([p.l1, 0.0, 0.0]), z),
    )
    structure = ChainStructure(joints, np.array([0.0, -p.g, 0.0]))
    return ChainParams(
        structure,
        mass=[p.m1, p.m2],
        com=[[p.lc1, 0.0, 0.0], [p.lc2, 0.0, 0.0]],
        inertia=[np.diag([p.I1, p.I1, p.I1]), np.diag([p.I2, p.I2, p.I2])],
        stiffness=[p.k1, p.k2],
        motor_inertia=[p.J1, p.J2],
        damping=[p.b1, p.b2],
    )


def _random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def random_chain(n: int, seed: int = 0, axes: str = "random"):
    """(ChainParams, MultibodyPlant, joints): n links with random frames, axes, masses,
    centres of mass and inertias, the same numbers in both models. `axes` "random" (any
    unit vector) or "z" (every joint about its frame's z, the URDF habit)."""
    rng = np.random.default_rng(seed)
    plant = MultibodyPlant(0.0)
    parent = plant.world_frame()
    joints, mass, com, inertia, drake_joints = [], [], [], [], []
    for i in range(n):
        R = _random_rotation(rng)
        origin = rng.uniform(-0.3, 0.3, 3) if i else np.zeros(3)
        axis = np.array([0.0, 0.0, 1.0]) if axes == "z" else rng.normal(size=3)
        axis = axis / np.linalg.norm(axis)
        m = rng.uniform(0.5, 4.0)
        c = rng.uniform(-0.15, 0.15, 3)
        a, b, d = rng.uniform(0.05, 0.4, 3)  # a box's sides: a physically valid inertia
        Rb = _random_rotation(rng)
        inertia_c = Rb @ np.diag([b * b + d * d, a * a + d * d, a * a + b * b]) @ Rb.T * m / 12
        joints.append(ChainJoint(f"j{i + 1}", R, origin, axis))
        mass.append(m)
        com.append(c)
        inertia.append(inertia_c)
        body = plant.AddRigidBody(
            f"link{i + 1}",
            SpatialInertia.MakeFromCentralInertia(
                m, c, RotationalInertia(*np.diag(inertia_c), *inertia_c[[0, 0, 1], [1, 2, 2]])
            ),
        )
        frame = plant.AddFrame(
            FixedOffsetFrame(f"f{i + 1}", parent, RigidTransform(RotationMatrix(R), origin))
        )
        drake_joints.append(
            plant.AddJoint(RevoluteJoint(f"j{i + 1}", frame, body.body_frame(), axis))
        )
        parent = body.body_frame()
    plant.Finalize()
    structure = ChainStructure(tuple(joints), np.asarray(plant.gravity_field().gravity_vector()))
    chain = ChainParams(
        structure,
        mass,
        com,
        inertia,
        stiffness=rng.uniform(200.0, 3000.0, n),
        motor_inertia=rng.uniform(0.05, 0.5, n),
        damping=rng.uniform(0.0, 0.2, n),
    )
    return chain, plant, drake_joints


#: A 3-joint SDFormat arm (a vertical shoulder joint, then two parallel pitch joints) with
#: a fixed base: a small arm for the n-joint runs, designed in seconds.
SDF_ARM = """<?xml version="1.0"?>
<sdf version="1.7">
  <model name="arm3">
    <link name="base"/>
    <joint name="fix" type="fixed"><parent>world</parent><child>base</child></joint>
    {links}
    <joint name="j1" type="revolute"><parent>base</parent><child>l1</child>
      <axis><xyz>0 0 1</xyz></axis></joint>
    <joint name="j2" type="revolute"><parent>l1</parent><child>l2</child>
      <pose>0 0 0.3 0 0 0</pose><axis><xyz>0 1 0</xyz></axis></joint>
    <joint name="j3" type="revolute"><parent>l2</parent><child>l3</child>
      <pose>0.4 0 0.3 0 0 0</pose><axis><xyz>0 1 0</xyz></axis></joint>
  </model>
</sdf>
"""


def write_sdf_arm(path) -> None:
    """Write `SDF_ARM` (links of 3, 2 and 1 kg) to `path`."""
    links = "".join(
        f'<link name="{name}"><pose>{pose}</pose><inertial><mass>{mass}</mass><inertia>'
        "<ixx>0.02</ixx><iyy>0.03</iyy><izz>0.015</izz><ixy>0.001</ixy><ixz>0</ixz>"
        "<iyz>0</iyz></inertia><pose>0.15 0.0 0.05 0 0 0</pose></inertial></link>"
        for name, mass, pose in (
            ("l1", 3.0, "0 0 0 0 0 0"),
            ("l2", 2.0, "0 0 0.3 0 0 0"),
            ("l3", 1.0, "0.4 0 0.3 0 0 0"),
        )
    )
    path.write_text(SDF_ARM.format(links=links))
