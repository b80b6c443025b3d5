"""An arm of n flexible revolute joints from a URDF or SDFormat file, through Drake's parser.

`load_chain_model` parses the file into a `MultibodyPlant` (no geometry: Drake then
does not need to read the meshes) and extracts the `model.chain.ChainParams` of the
arm's joints:

- the joints: `joints` (names, base to tip), or the movable joints on the path from the
  base to the body of `tip_frame`, or, with neither, every revolute joint of the file
  when they lie on one path; each must be revolute (a continuous joint is one);
- every other movable joint (a gripper's fingers, prismatic or mimic; a revolute joint
  off the chain) is welded at the position `weld` gives it (0 by default), and its
  bodies count in the link they hang from; a base the file leaves free (Drake would
  give it a floating joint) is welded to the world where the file puts it;
- per joint, the frame on the previous link and the axis (the package's angle q_i is
  the file's joint angle), and per link (every body between joint i and joint i + 1,
  welded ones included) the mass, centre of mass and rotational inertia, in the frame
  of joint i's child side;
- gravity: the file's world gravity (Drake's default -9.81 m/s^2 along z) or `gravity`;
- per joint: the stiffness k (`stiffness`, which a URDF cannot express), the reflected
  motor inertia J (Drake's `drake:rotor_inertia` x `drake:gear_ratio`^2 where the file
  has them, else `motor_inertia`), and the motor-side damping b (`damping`, else the
  file's joint damping, moved from the link side to the motor side as for the planar
  arm, `systems.arm_file`).

The extraction is checked against the file's own plant when it is loaded (with the other
joints at their weld positions and the rotor inertias set to zero, since in the
flexible-joint model they belong to the motors): M, C dq and G at random states, to a
relative 1e-9, and M must be positive definite. What cannot be handled (a prismatic joint
on the arm's chain, joints off one path, a missing value) raises `ModelFileError` in one
line that names the YAML key to change.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, JointIndex

from fjr_drake.errors import ModelFileError
from fjr_drake.model import rigid_body
from fjr_drake.model.chain import ChainJoint, ChainParams, ChainStructure
from fjr_drake.systems.model_file import installed_packages, parse_into, resolve

__all__ = [
    "ChainModel",
    "design_range",
    "installed_packages",
    "load_chain_model",
    "parse_chain_file",
]

#: The extraction must reproduce the file's M, C dq and G to this relative error.
CROSS_CHECK_RTOL = 1e-9


def parse_chain_file(plant: MultibodyPlant, source: str, packages=None, ignored=None) -> list:
    """Parse `source` (a path or a package:// / file:// URL) into `plant`, without geometry
    (`systems.model_file.parse_into`)."""
    return parse_into(plant, None, source, packages, ignored)


@dataclass(frozen=True, eq=False)
class ChainModel:
    """An arm extracted from a model file: its `ChainParams` and what was done to get them."""

    params: ChainParams
    source: str  # the path or URL as given
    path: str  # the file it resolved to
    joint_names: tuple[str, ...]  # the arm's joints, base to tip
    welded: Mapping[str, float]  # the other movable joints and the position they are held at
    base: str  # the body the chain starts from
    base_welded: bool  # whether the file left it free and it was welded to the world
    sources: Mapping[str, str]  # where each per-joint value came from
    cross_check: Mapping[str, float]  # the worst relative errors against the file's plant
    # (n, 2) rad: the file's joint limits as one interval of at most a turn (`design_range`)
    limits: np.ndarray = field(default=None, repr=False)
    packages: Mapping[str, str] = field(default_factory=dict, repr=False)
    ignored: Mapping[str, int] = field(default_factory=dict)  # tags Drake read past: count

    @property
    def n(self) -> int:
        return self.params.n

    def dropped(self) -> list[str]:
        """What the file has that the arm does not use, one line each (for reports)."""
        out = [f"joint '{name}' welded at {value:g}" for name, value in self.welded.items()]
        if self.base_welded:
            out.append(f"the free base '{self.base}' welded to the world where the file puts it")
        if self.ignored:
            tags = ", ".join(f"{tag} ({count}x)" for tag, count in self.ignored.items())
            out.append(f"tags Drake's parser ignores: {tags}")
        return out

    def describe(self) -> str:
        p = self.params
        lines = [f"{self.source} ({self.path}): {self.n} joints from '{self.base}'"]
        for i, name in enumerate(self.joint_names):
            lines.append(
                f"  {name}: link mass {p.mass[i]:.4g} kg, k {p.stiffness[i]:.4g} N m/rad "
                f"[{self.sources.get(f'k{i}', '')}], J {p.motor_inertia[i]:.4g} kg m^2 "
                f"[{self.sources.get(f'J{i}', '')}], b {p.damping[i]:.4g} N m s/rad "
                f"[{self.sources.get(f'b{i}', '')}]"
            )
        for line in self.dropped():
            lines.append(f"  {line}")
        return "\n".join(lines)


def _per_joint(name: str, value, n: int, *, allow_zero=False, allow_none=False, required=False):
    """A per-joint value as n floats (or None entries): a scalar for every joint, a list of n."""
    if value is None:
        if required:
            raise ModelFileError(f"arm.{name} is required: one value per joint or one for all")
        return [None] * n
    values = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value]
    if len(values) == 1:
        values = values * n
    if len(values) != n:
        raise ModelFileError(
            f"arm.{name} has {len(values)} entries but the arm has {n} joints: give one per "
            "joint or one for all"
        )
    out = []
    for k, v in enumerate(values):
        if v is None and allow_none:
            out.append(None)
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)):
            raise ModelFileError(f"arm.{name}[{k}] must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
            raise ModelFileError(
                f"arm.{name}[{k}] must be finite and {'>= 0' if allow_zero else '> 0'}, got {v!r}"
            )
        out.append(v)
    return out


def _movable(plant) -> list:
    return [
        plant.get_joint(JointIndex(k))
        for k in range(plant.num_joints())
        if plant.get_joint(JointIndex(k)).num_velocities() > 0
    ]


def _inboard(plant, body, movable_by_child) -> list:
    """The movable joints on the path from the base to `body`, base first."""
    path = []
    joints_by_child = {}
    for k in range(plant.num_joints()):
        j = plant.get_joint(JointIndex(k))
        joints_by_child[j.child_body().index()] = j
    while body.index() in joints_by_child:
        joint = joints_by_child[body.index()]
        if joint.index() in movable_by_child:
            path.append(joint)
        body = joint.parent_body()
    return list(reversed(path))


def _choose_joints(plant, source, joints, tip_frame) -> list:
    movable = _movable(plant)
    by_name: dict[str, list] = {}
    for j in movable:
        by_name.setdefault(j.name(), []).append(j)
    movable_ids = {j.index() for j in movable}
    if joints:
        chosen = []
        for name in joints:
            found = by_name.get(name, [])
            if not found:
                names = ", ".join(sorted(by_name)) or "none"
                raise ModelFileError(
                    f"{source}: arm.joints names '{name}', which is not a movable joint of the "
                    f"file (its movable joints: {names})"
                )
            if len(found) > 1:
                raise ModelFileError(f"{source}: arm.joints: '{name}' names several joints")
            chosen.append(found[0])
        tip_body = chosen[-1].child_body()
        path = _inboard(plant, tip_body, movable_ids)
        if [j.index() for j in path if j.index() in {c.index() for c in chosen}] != [
            c.index() for c in chosen
        ]:
            raise ModelFileError(
                f"{source}: arm.joints must be joints of one serial chain, listed from the base "
                f"to the tip; the path to '{chosen[-1].name()}' is "
                f"{[j.name() for j in path]}"
            )
    elif tip_frame:
        if not plant.HasFrameNamed(tip_frame):
            raise ModelFileError(f"{source}: arm.tip_frame: the file has no frame '{tip_frame}'")
        chosen = _inboard(plant, plant.GetFrameByName(tip_frame).body(), movable_ids)
    else:
        revolute = [j for j in movable if j.type_name() == "revolute"]
        if not revolute:
            raise ModelFileError(f"{source}: the file has no revolute joint (arm.model)")
        # the revolute joints must lie on one path: the longest inboard path holds them all
        paths = [_inboard(plant, j.child_body(), movable_ids) for j in revolute]
        longest = max(paths, key=len)
        if {j.index() for j in revolute} - {j.index() for j in longest}:
            raise ModelFileError(
                f"{source}: the file's revolute joints do not lie on one serial chain; say which "
                "are the arm's with arm.joints (names, base to tip) or arm.tip_frame"
            )
        chosen = longest  # a prismatic slide on that path is refused below
    if not chosen:
        raise ModelFileError(
            f"{source}: no movable joint on the chain (arm.joints / arm.tip_frame)"
        )
    for j in chosen:
        if j.type_name() != "revolute":
            raise ModelFileError(
                f"{source}: joint '{j.name()}' on the arm's chain is a {j.type_name()} joint; "
                "the arm needs revolute joints: weld it (arm.weld: {"
                f"{j.name()}: POSITION}}) and list the others in arm.joints"
            )
    return chosen


def _subtree(plant, body) -> set:
    """Body indices of `body` and everything attached outboard of it."""
    out = {body.index()}
    joints = [plant.get_joint(JointIndex(k)) for k in range(plant.num_joints())]
    changed = True
    while changed:
        changed = False
        for j in joints:
            if j.parent_body().index() in out and j.child_body().index() not in out:
                out.add(j.child_body().index())
                changed = True
    return out


def load_chain_model(
    model,
    *,
    stiffness,
    motor_inertia=None,
    damping=None,
    joints: Sequence[str] | None = None,
    tip_frame: str | None = None,
    weld: Mapping[str, float] | None = None,
    gravity: Sequence[float] | None = None,
    packages: Mapping[str, str] | None = None,
    samples: int = 20,
) -> ChainModel:
    """The n-joint arm of the URDF/SDFormat file `model` (module docstring). `stiffness`,
    `motor_inertia` and `damping` are one value per joint or one for all; a
    `motor_inertia` entry may be None where the file gives `drake:rotor_inertia`."""
    source = os.fspath(model)
    weld = {str(k): float(v) for k, v in dict(weld or {}).items()}
    for name, value in weld.items():
        if not math.isfinite(value):
            raise ModelFileError(f"arm.weld.{name} must be a finite position, got {value!r}")
    plant = MultibodyPlant(time_step=0.0)
    ignored: dict[str, int] = {}
    parse_chain_file(plant, source, packages, ignored)
    if gravity is not None:
        g_vec = np.asarray(gravity, float)
        if g_vec.shape != (3,) or not np.all(np.isfinite(g_vec)):
            raise ModelFileError(f"arm.gravity must be a finite [x, y, z] (m/s^2), got {gravity!r}")
        plant.mutable_gravity_field().set_gravity_vector(g_vec)

    chosen = _choose_joints(plant, source, joints, tip_frame)
    names = tuple(j.name() for j in chosen)
    chosen_ids = {j.index() for j in chosen}
    base_body = chosen[0].parent_body()
    # the chain's root: the body the first joint hangs from, and everything rigidly below it
    root = base_body
    joints_by_child = {
        plant.get_joint(JointIndex(k)).child_body().index(): plant.get_joint(JointIndex(k))
        for k in range(plant.num_joints())
    }
    while root.index() in joints_by_child:
        root = joints_by_child[root.index()].parent_body()
    base_welded = root.index() != plant.world_body().index()
    if base_welded:
        free = root
        plant.WeldFrames(plant.world_frame(), free.body_frame())
    others = [j for j in _movable(plant) if j.index() not in chosen_ids]
    unknown = sorted(set(weld) - {j.name() for j in others})
    if unknown:
        raise ModelFileError(
            f"{source}: arm.weld names {unknown}, which are not movable joints off the arm "
            f"(those are: {sorted(j.name() for j in others) or 'none'})"
        )
    welded = {j.name(): weld.get(j.name(), 0.0) for j in others}
    plant.Finalize()

    context = plant.CreateDefaultContext()
    positions = np.zeros(plant.num_positions())
    for j in others:
        if j.num_positions() != 1:
            raise ModelFileError(
                f"{source}: joint '{j.name()}' ({j.type_name()}) off the arm has "
                f"{j.num_positions()} positions; the arm can only weld one-position joints"
            )
        positions[j.position_start()] = welded[j.name()]
    plant.SetPositions(context, positions)
    for k in range(plant.num_actuators()):  # rotor inertia belongs to the motors
        plant.get_joint_actuator(JointActuatorIndex(k)).SetRotorInertia(context, 0.0)

    # -- the skeleton: joint i's frame on the previous chain frame, its axis
    chain_joints = []
    previous = plant.world_frame()
    for j in chosen:
        X = plant.CalcRelativeTransform(context, previous, j.frame_on_parent())
        axis = np.asarray(j.revolute_axis(), float)
        chain_joints.append(
            ChainJoint(
                j.name(), X.rotation().matrix(), X.translation(), axis / np.linalg.norm(axis)
            )
        )
        previous = j.frame_on_child()
    structure = ChainStructure(
        tuple(chain_joints), np.asarray(plant.gravity_field().gravity_vector())
    )

    # -- the links: the bodies outboard of joint i and not outboard of joint i + 1
    mass, com, inertia = [], [], []
    for i, j in enumerate(chosen):
        bodies = _subtree(plant, j.child_body())
        if i + 1 < len(chosen):
            bodies -= _subtree(plant, chosen[i + 1].child_body())
        spatial = plant.CalcSpatialInertia(context, j.frame_on_child(), sorted(bodies))
        m = spatial.get_mass()
        if not (math.isfinite(m) and m >= 0.0):
            raise ModelFileError(f"{source}: the link after joint '{j.name()}' has mass {m!r}")
        c = np.asarray(spatial.get_com(), float) if m > 0 else np.zeros(3)
        about_com = spatial.Shift(c) if m > 0 else spatial
        mass.append(m)
        com.append(c)
        inertia.append(about_com.CalcRotationalInertia().CopyToFullMatrix3())

    # -- the motors
    n = len(chosen)
    k_values = _per_joint("stiffness", stiffness, n, required=True)
    given_J = _per_joint("motor_inertia", motor_inertia, n, allow_none=True)
    b_given = None if damping is None else _per_joint("damping", damping, n, allow_zero=True)
    actuators = {}
    for k in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(k))
        actuators[actuator.joint().index()] = actuator
    sources: dict[str, str] = {}
    J_values = []
    for i, j in enumerate(chosen):
        actuator = actuators.get(j.index())
        reflected = actuator.default_reflected_inertia() if actuator is not None else 0.0
        if reflected > 0.0:
            if given_J[i] is not None and not math.isclose(given_J[i], reflected, rel_tol=1e-9):
                raise ModelFileError(
                    f"{source}: the file gives joint '{j.name()}' a reflected motor inertia of "
                    f"{reflected:.6g} kg m^2 (drake:rotor_inertia x drake:gear_ratio^2) and "
                    f"arm.motor_inertia[{i}] says {given_J[i]:.6g}: drop it (null) or make them "
                    "agree"
                )
            J_values.append(reflected)
            sources[f"J{i}"] = "file (drake:rotor_inertia x drake:gear_ratio^2)"
        elif given_J[i] is not None:
            J_values.append(given_J[i])
            sources[f"J{i}"] = "arm.motor_inertia"
        else:
            raise ModelFileError(
                f"{source}: joint '{j.name()}' has no drake:rotor_inertia; give "
                f"arm.motor_inertia (kg m^2 reflected through the gearbox, one per joint or one "
                "for all)"
            )
        sources[f"k{i}"] = "arm.stiffness"
        sources[f"b{i}"] = "arm.damping" if b_given is not None else "file (joint damping)"
    b_values = b_given if b_given is not None else [j.default_damping() for j in chosen]
    try:
        params = ChainParams(structure, mass, com, inertia, k_values, J_values, b_values)
    except ValueError as exc:
        raise ModelFileError(f"{source}: the extracted arm is not valid: {exc}") from None

    errors = cross_check(params, plant, context, chosen, samples=samples)
    if max(errors.values()) > CROSS_CHECK_RTOL:
        raise ModelFileError(
            f"{source}: the extracted chain does not reproduce the file's dynamics (relative "
            f"errors {errors}, limit {CROSS_CHECK_RTOL:g})"
        )
    limits = np.array(
        [design_range(j.position_lower_limits()[0], j.position_upper_limits()[0]) for j in chosen]
    )
    return ChainModel(
        params=params,
        limits=limits,
        source=source,
        path=resolve(source, packages),
        joint_names=names,
        welded=welded,
        base=base_body.name(),
        base_welded=base_welded,
        sources=sources,
        cross_check=errors,
        packages=dict(packages or {}),
        ignored=ignored,
    )


def design_range(lower: float, upper: float) -> list[float]:
    """The angles a joint with the file's limits [lower, upper] can take, as one interval
    of at most a turn: [lower, upper] itself when it spans less than a turn (a Kinova's
    [0.82, 5.46] rad stays whole: clipping it to [-pi, pi] would cut off the poses past
    pi), else [-pi, pi], which holds every pose of a revolute joint once (the dynamics are
    2 pi-periodic in its angle), as for a continuous joint without limits."""
    lower, upper = float(lower), float(upper)
    if math.isfinite(lower) and math.isfinite(upper) and upper - lower < 2.0 * math.pi:
        return [lower, upper]
    return [-math.pi, math.pi]


def cross_check(params: ChainParams, plant, context, joints, samples: int = 20, seed: int = 0):
    """The worst relative errors {"M", "Cdq", "G"} of the chain's passes against the file's
    plant at `samples` random states (arm joints in [-pi, pi], speeds in [-3, 3] rad/s), the
    other joints held where `context` has them; and M must be positive definite."""
    rng = np.random.default_rng(seed)
    q_index = [j.position_start() for j in joints]
    v_index = [j.velocity_start() for j in joints]
    positions = plant.GetPositions(context).copy()
    worst = {"M": 0.0, "Cdq": 0.0, "G": 0.0}
    for _ in range(samples):
        q, dq = rng.uniform(-np.pi, np.pi, len(joints)), rng.uniform(-3.0, 3.0, len(joints))
        x = positions.copy()
        x[q_index] = q
        v = np.zeros(plant.num_velocities())
        v[v_index] = dq
        plant.SetPositions(context, x)
        plant.SetVelocities(context, v)
        M = plant.CalcMassMatrix(context)[np.ix_(v_index, v_index)]
        bias = plant.CalcBiasTerm(context)[v_index]
        G = -plant.CalcGravityGeneralizedForces(context)[v_index]
        mine = np.asarray(rigid_body.mass_matrix(q, params), float)
        if np.min(np.linalg.eigvalsh(mine)) <= 0.0:
            raise ModelFileError(
                f"the arm's mass matrix is not positive definite at q = {q.round(3).tolist()}: "
                "a link without mass or inertia (arm.joints)"
            )
        grav = np.asarray(rigid_body.gravity(q, params), float)
        cdq = np.asarray(rigid_body.inverse_dynamics(q, dq, dq, None, params, gravity=False), float)
        for key, a, b in (("M", mine, M), ("Cdq", cdq, bias), ("G", grav, G)):
            scale = max(float(np.max(np.abs(b))), 1e-12 * max(1.0, float(np.max(np.abs(M)))))
            worst[key] = max(worst[key], float(np.max(np.abs(a - b))) / scale)
    plant.SetPositions(context, positions)
    return worst
