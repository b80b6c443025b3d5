"""What `systems.arm_file.load_arm_model` returns: the planar arm a model file holds
(`ArmModel`: its `ArmParams`, the map from the package's angles to the file's joints, the
file's own MultibodyPlant), and the one-line account of what the planar model leaves out."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Role, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JointActuatorIndex

from fjr_drake.model.params import ArmParams
from fjr_drake.systems.model_geometry import geometry_support
from fjr_drake.systems.multibody import multibody_terms

__all__ = ["ArmModel", "dropped_text"]


@dataclass(frozen=True, eq=False)
class ArmModel:
    """An arm extracted from a model file: its `ArmParams`, the angle map to the file's
    joints, and the file's own (finalized, continuous-time) MultibodyPlant."""

    params: ArmParams
    source: str  # the path or URL as given
    path: str  # the file it resolved to
    joint_names: tuple[str, str]  # joint 1 (shoulder), joint 2 (elbow), as in the file
    joint_instances: tuple[str, str]  # the model instance of each joint
    link_bodies: tuple[tuple[str, ...], tuple[str, ...]]  # the bodies of each link
    #: q_file = offset + sign * q, per joint (rad; sign +1 or -1).
    offset: np.ndarray
    sign: np.ndarray
    #: The package's plane frame P in the file's world: origin on joint 1's axis, x the
    #: arm's horizontal (q1 = 0), z up (against gravity), y = -(joint 1's axis), the
    #: layout of `systems.multibody` (whose arm lies in P's x-z plane).
    X_WP: RigidTransform
    gravity: np.ndarray  # m/s^2, the plant's gravity vector in the world frame
    actuated: tuple[bool, bool]  # whether the file gives the joint an actuator
    rotor_inertia: np.ndarray  # kg m^2, the file's drake:rotor_inertia (0: none)
    gear_ratio: np.ndarray  # the file's drake:gear_ratio (1: none)
    file_damping: np.ndarray  # N m s/rad, the joints' damping in the file
    #: Where each ArmParams field came from ("file", "argument", ...), for reports.
    sources: Mapping[str, str]
    plant: MultibodyPlant = field(repr=False)
    scene_graph: SceneGraph = field(repr=False)
    packages: Mapping[str, str] = field(default_factory=dict, repr=False)
    #: What the planar model left out of the file, within `tolerance` (module docstring):
    #: each centre of mass's distance from its link's line (m and relative to the link's
    #: length), the angle between the joint axes (rad), gravity's component along the
    #: axis (relative), and the cross-check's relative errors of M, C dq and G.
    dropped: Mapping[str, float] = field(default_factory=dict)

    def _joints(self, plant: MultibodyPlant | None = None):
        plant = self.plant if plant is None else plant
        return [
            plant.GetJointByName(name, plant.GetModelInstanceByName(instance))
            for name, instance in zip(self.joint_names, self.joint_instances, strict=True)
        ]

    def to_file_angles(self, q) -> np.ndarray:
        """(q_file of joint 1, q_file of joint 2) for the package's angles q."""
        return self.offset + self.sign * np.asarray(q, float)

    def from_file_angles(self, q_file) -> np.ndarray:
        """Inverse of `to_file_angles`."""
        return self.sign * (np.asarray(q_file, float) - self.offset)

    def to_file_positions(self, q) -> np.ndarray:
        """The file plant's position vector (in its own order) at the package's angles q."""
        out = np.zeros(self.plant.num_positions())
        for joint, value in zip(self._joints(), self.to_file_angles(q), strict=True):
            out[joint.position_start()] = value
        return out

    def to_file_velocities(self, dq) -> np.ndarray:
        """The file plant's velocity vector at the package's rates dq."""
        out = np.zeros(self.plant.num_velocities())
        for joint, value in zip(self._joints(), self.sign * np.asarray(dq, float), strict=True):
            out[joint.velocity_start()] = value
        return out

    def set_file_angles(self, plant: MultibodyPlant, context, q) -> None:
        """Set the file's two joints in `plant` (this file parsed into it, with
        `parse_into`, among other models) at the package's angles q."""
        for joint, value in zip(self._joints(plant), self.to_file_angles(q), strict=True):
            joint.set_angle(context, float(value))

    def plant_terms(self, q, dq, context=None):
        """(M, C dq, G) of the file's plant at the package's (q, dq), in the package's
        coordinates (tau = S tau_file, S = diag(sign)), without the motors' reflected
        inertia (Drake adds it to M; in the flexible-joint model it is the motors')."""
        if context is None:
            context = self.link_context()
        index = [joint.velocity_start() for joint in self._joints()]
        mass, bias, grav = multibody_terms(
            self.plant, context, self.to_file_positions(q), self.to_file_velocities(dq)
        )
        s = self.sign
        return (
            s[:, None] * mass[np.ix_(index, index)] * s[None, :],
            s * bias[index],
            s * grav[index],
        )

    def link_context(self):
        """A context of the file's plant with the actuators' rotor inertia set to zero."""
        context = self.plant.CreateDefaultContext()
        for k in range(self.plant.num_actuators()):
            self.plant.get_joint_actuator(JointActuatorIndex(k)).SetRotorInertia(context, 0.0)
        return context

    def depth_extent(self) -> tuple[float, float]:
        """(min, max) of the y coordinate in the plane frame P (along -(joint 1's axis)) over
        the file's visual geometry; the same at every pose, since the joints turn about y.
        (0, 0) without visual geometry."""
        context = self.plant.CreateDefaultContext()
        bodies = [self.plant.get_body(BodyIndex(k)) for k in range(self.plant.num_bodies())]
        y_P = self.X_WP.rotation().col(1)
        o = float(self.X_WP.translation() @ y_P)
        roles = (Role.kIllustration,)
        high = geometry_support(self.plant, self.scene_graph, context, bodies, y_P, roles)[0]
        low = geometry_support(self.plant, self.scene_graph, context, bodies, -y_P, roles)[0]
        if high is None:
            return 0.0, 0.0
        return float(-low - o), float(high - o)

    def describe(self) -> str:
        """Several lines: every field with where it came from, and the angle map."""
        lines = [f"{self.source} ({self.path})"]
        for name, value in self.params.to_mapping().items():
            lines.append(f"  {name} = {value:.6g}  [{self.sources.get(name, '')}]")
        for k, joint in enumerate(self.joint_names):
            lines.append(
                f"  q_file[{joint}] = {self.offset[k]:+.6g} {'+' if self.sign[k] > 0 else '-'} "
                f"q{k + 1}"
            )
        if self.dropped:
            lines.append("  left out by the planar model: " + dropped_text(self.dropped))
        return "\n".join(lines)


def dropped_text(dropped: Mapping[str, float]) -> str:
    """`ArmModel.dropped` as one line."""
    parts = []
    for k in (1, 2):
        if f"com{k}_off_line_m" in dropped:
            parts.append(
                f"centre of mass {k} {dropped[f'com{k}_off_line_m']:.3g} m off its line "
                f"({dropped[f'com{k}_off_line']:.2g} of the length)"
            )
    if "axes_angle_rad" in dropped:
        parts.append(f"axes {dropped['axes_angle_rad']:.2g} rad from parallel")
    if "gravity_out_of_plane" in dropped:
        parts.append(f"gravity {dropped['gravity_out_of_plane']:.2g} out of the plane")
    errors = [f"{n} {dropped[f'model_error_{n}']:.2g}" for n in ("M", "Cdq", "G")
              if f"model_error_{n}" in dropped]  # fmt: skip
    if errors:
        parts.append("relative model error " + ", ".join(errors))
    return "; ".join(parts)
