"""The arm's `ArmParams` from a URDF or SDFormat model file, through Drake's parser.

`load_arm_model` parses the file into a `MultibodyPlant` (Drake's `Parser`;
`package://` URLs resolve through Drake's package map, so
`package://drake/examples/acrobot/Acrobot.urdf` is the Acrobot shipped with the
drake wheel) and reads, at the file's zero pose, for a serial chain of two
parallel revolute joints on a fixed base:

- l1: joint 1 to joint 2, in the plane normal to the joint axes;
- m1, m2, lc1, lc2, I1, I2: mass, centre of mass (distance from the link's
  inboard joint along the link's line) and rotational inertia about the joint
  axis through the centre of mass, of each link, a link being the child body of
  its joint together with every body welded to it;
- g: the magnitude of the plant's gravity (Drake's default, -9.81 m/s^2 along
  the world's z, unless `gravity` says otherwise), which must lie in the arm's
  plane; its direction defines "down";
- l2: joint 2 to the tip of link 2: the origin of `tip_frame` if given, else the
  `l2` argument if given, else how far link 2's visual geometry (or, without any,
  its collision geometry) reaches along the link;
- J1, J2 (reflected motor inertia): Drake's actuator tags where the file has them
  (`drake:rotor_inertia`, `drake:gear_ratio`; J = rotor_inertia * gear_ratio^2,
  `JointActuator.default_reflected_inertia`), else `motor_inertia`;
- b1, b2: the joints' damping in the file (`<dynamics damping>` in URDF,
  `<axis><dynamics><damping>` in SDFormat), unless `damping` is given. The file's
  damping acts on the link side, `b dq`; the package's B acts on the motor side,
  `B dtheta` in (14). Taking b = the file's damping keeps the dissipation of slow
  motions (where the joint deflection rate dtheta - dq is small next to dq) and
  moves it from the link to the motor: the link side is then undamped, and the
  spring's oscillation (theta - q) is damped only through the motor. Pass `damping`
  for a measured motor-side value;
- k1, k2: joint stiffness, which a URDF cannot express, from `stiffness`.

The link's "line" is joint 1 to joint 2 for link 1 and joint 2 to the tip (or,
without a tip frame, joint 2 to its centre of mass) for link 2; a centre of mass
off that line by more than `tolerance` (relative to the link's length) is
refused, because the planar model of `model.dynamics` has none. Within it the centre
of mass is taken on the line (its projection), the axes as parallel and gravity in the
plane; `ArmModel.dropped` records how much each of these left out, and the cross-check
(below) measures what that costs in M, C dq and G. The default tolerance, 1e-3, passes
what CAD exports carry (SolidWorks' URDF exporter writes centres of mass to 5 digits:
micrometre offsets on a 0.1 m link, 2e-5 of its length; axes from rounded `rpy`
angles, ~1e-6 rad) and keeps the model error of that order, far inside the +-20 % the
design covers; a real offset of a few millimetres is refused, naming `arm.tolerance`.

The package's angles differ from the file's: q = 0 is a link along the arm's
horizontal, counter-clockwise positive seen from the side joint 1's axis points
to, with gravity "down", q2 relative to link 1 (docs/paper.md). Per joint,
`q_file = offset + sign * q`: `ArmModel.to_file_positions` maps q (and
`to_file_velocities` dq) to the file plant's positions (velocities), which is how
the file's plant is compared (`cross_check`) and drawn (`output.animation`).
The extraction is checked against the file's plant at random states when it is
loaded: M, C dq and G of the extracted `ArmParams` (through `model.dynamics`)
against `CalcMassMatrix`, `CalcBiasTerm` and `-CalcGravityGeneralizedForces`.

Anything else (fewer or more than two joints, a prismatic, ball or floating joint,
non-parallel axes, two joints on the base, gravity out of the plane, a centre of
mass off the line, a value the file lacks and no argument gives) raises
`ModelFileError`, saying what was found and what is needed, with the scenario's YAML
keys (`arm.l2`, `arm.tip_frame`, `arm.tolerance`, ...) for what the user can give.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import numpy as np
from pydrake.geometry import (
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JointActuatorIndex,
    JointIndex,
    RevoluteJoint,
)

from fjr_drake.errors import ModelFileError
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.arm import DEFAULT_TOLERANCE, ArmSpec
from fjr_drake.systems.arm_model import ArmModel, dropped_text
from fjr_drake.systems.model_file import parse_into, resolve
from fjr_drake.systems.model_geometry import geometry_support, unit
from fjr_drake.systems.multibody import add_arm_links

__all__ = [
    "CROSS_CHECK_FACTOR",
    "DEFAULT_TOLERANCE",
    "ArmModel",
    "add_plane_arm_links",
    "arm_from_spec",
    "cross_check",
    "dropped_text",
    "load_arm_model",
    "parse_into",
]

#: The cross-check's limit on the relative errors of M, C dq and G is 1e-9 + this
#: factor times the tolerance: the projection of a centre of mass a relative distance
#: e off its line changes G by about e and M by less (measured: G off by 3.1e-5 on the
#: double pendulum, whose offset is 2.2e-5 of its link).
CROSS_CHECK_FACTOR = 10.0


def _pair(name: str, values, *, allow_zero: bool = False, allow_none: bool = False):
    """Two finite numbers (> 0, or >= 0 with allow_zero), or None entries if allowed."""
    if values is None:
        return None
    try:
        values = list(values)
    except TypeError:
        raise ValueError(f"{name} must be two numbers [joint 1, joint 2], got {values!r}") from None
    if len(values) != 2:
        raise ValueError(f"{name} must be two numbers [joint 1, joint 2], got {values!r}")
    out = []
    for k, value in enumerate(values):
        if value is None and allow_none:
            out.append(None)
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
            raise ValueError(f"{name}[{k}] must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
            bound = ">= 0" if allow_zero else "> 0"
            raise ValueError(f"{name}[{k}] must be finite and {bound}, got {value!r}")
        out.append(value)
    return out


def _raised(x: float) -> str:
    """A round tolerance (1, 2 or 5 x 10^k) above the relative value x."""
    k = math.floor(math.log10(x))
    return next(f"{m * 10.0**k:g}" for m in (1, 2, 5, 10) if m * 10.0**k > x)


def _joint_kind(joint) -> str:
    if joint.type_name() in ("quaternion_floating", "rpy_floating") or joint.is_ephemeral():
        return "floating"
    return joint.type_name()


def load_arm_model(
    model,
    *,
    stiffness: Sequence[float],
    motor_inertia: Sequence[float | None] | None = None,
    damping: Sequence[float] | None = None,
    l2: float | None = None,
    tip_frame: str | None = None,
    gravity: Sequence[float] | None = None,
    packages: Mapping[str, str] | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
    verify: bool = True,
) -> ArmModel:
    """The arm of the URDF/SDFormat file `model` (a path, or a `package://` or
    `file://` URL resolved through Drake's package map; `packages` adds
    {name: folder} entries to it). See the module's docstring for what is read from
    where.

    `stiffness` [k1, k2] (N m/rad) is required; `motor_inertia` [J1, J2] (kg m^2,
    reflected through the gearbox) is needed for each joint whose actuator has no
    `drake:rotor_inertia` (an entry may be None where the file has it; a value that
    contradicts the file's is refused); `damping` [b1, b2] (N m s/rad, motor side)
    replaces the file's joint damping; `l2` (m) is link 2's length when there is no
    tip frame (it then replaces the geometry's reach); `tip_frame` names a frame on
    link 2 at its tip; `gravity` (m/s^2, world frame) replaces Drake's default
    [0, 0, -9.81]. `tolerance` is relative: the sine of an angle (axes, gravity) or an
    offset over a length (centres of mass). With `verify`, the extracted M, C dq and G
    are compared with the file's plant at 20 random states and a relative error above
    1e-9 + CROSS_CHECK_FACTOR * tolerance raises ModelFileError (a centre of mass off
    its line within `tolerance` is approximated by its projection).

    The messages name the keys of a scenario's `arm:` (`arm.l2`, `arm.tip_frame`, ...),
    which are these arguments' names.
    """
    source = os.fspath(model)
    stiffness = _pair("arm.stiffness", stiffness)
    if stiffness is None:
        raise ValueError("arm.stiffness [k1, k2] (N m/rad) is required: a model file has none")
    motor_inertia = _pair("arm.motor_inertia", motor_inertia, allow_none=True)
    damping = _pair("arm.damping", damping, allow_zero=True)
    if l2 is not None and tip_frame:
        raise ValueError("give either arm.l2 or arm.tip_frame (link 2's length), not both")
    if l2 is not None:
        if isinstance(l2, bool) or not isinstance(l2, (int, float, np.floating)):
            raise ValueError(f"arm.l2 must be a length in m, got {l2!r}")
        if not (math.isfinite(l2) and l2 > 0.0):
            raise ValueError(f"arm.l2 must be finite and > 0 (m), got {l2!r}")
        l2 = float(l2)
    if not (math.isfinite(tolerance) and 0.0 < tolerance < 0.1):
        raise ValueError(f"arm.tolerance must be in (0, 0.1), got {tolerance!r}")

    def refuse(found: str, needed: str):
        raise ModelFileError(f"{source}: {found}; {needed}")

    plant = MultibodyPlant(time_step=0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parse_into(plant, scene_graph, source, packages)
    if gravity is not None:
        g_vec = np.asarray(gravity, float)
        if g_vec.shape != (3,) or not np.all(np.isfinite(g_vec)):
            raise ValueError(f"arm.gravity must be a finite 3-vector (m/s^2), got {gravity!r}")
        plant.mutable_gravity_field().set_gravity_vector(g_vec)
    plant.Finalize()

    # -- the joints: two revolute joints in series on a fixed base
    joints = [plant.get_joint(JointIndex(k)) for k in range(plant.num_joints())]
    mobile = [j for j in joints if j.num_velocities() > 0]
    for joint in mobile:
        kind = _joint_kind(joint)
        if kind == "floating":
            refuse(
                f"a floating base: body '{joint.child_body().name()}' is not attached to the "
                f"world, so Drake gives it a 6-dof floating joint",
                "the arm needs a fixed base: weld it to the world (URDF: a joint of type "
                "'fixed' with parent link 'world'; SDFormat: a fixed joint with parent "
                "'world')",
            )
        if kind != "revolute":
            refuse(
                f"joint '{joint.name()}' is a {kind} joint",
                "the arm needs exactly two revolute (or continuous) joints",
            )
    if len(mobile) != 2:
        names = ", ".join(f"'{j.name()}'" for j in mobile) or "none"
        refuse(
            f"{len(mobile)} revolute joint(s) ({names})",
            "the arm needs exactly two, in series (weld or remove the others)",
        )
    base = {b.index() for b in plant.GetBodiesWeldedTo(plant.world_body())}
    first = [j for j in mobile if j.parent_body().index() in base]
    if len(first) != 1:
        refuse(
            f"joints '{mobile[0].name()}' and '{mobile[1].name()}' both hang from the base",
            "the arm needs a serial chain: base - joint 1 - link 1 - joint 2 - link 2",
        )
    joint1 = first[0]
    joint2 = mobile[1] if mobile[0] is joint1 else mobile[0]
    link1 = plant.GetBodiesWeldedTo(joint1.child_body())
    link2 = plant.GetBodiesWeldedTo(joint2.child_body())
    if joint2.parent_body().index() not in {b.index() for b in link1}:
        refuse(
            f"joint '{joint2.name()}' hangs from body '{joint2.parent_body().name()}', not "
            f"from link 1 (the child of joint '{joint1.name()}')",
            "the arm needs a serial chain: base - joint 1 - link 1 - joint 2 - link 2",
        )
    assert isinstance(joint1, RevoluteJoint) and isinstance(joint2, RevoluteJoint)

    # -- axes, origins and gravity at the file's zero pose, in the world frame
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(plant.num_positions()))
    X_WF1 = joint1.frame_on_parent().CalcPoseInWorld(context)
    X_WF2 = joint2.frame_on_parent().CalcPoseInWorld(context)
    o1, o2 = X_WF1.translation(), X_WF2.translation()
    a1 = unit(X_WF1.rotation() @ joint1.revolute_axis())
    a2 = unit(X_WF2.rotation() @ joint2.revolute_axis())
    sin_axes = float(np.linalg.norm(np.cross(a1, a2)))
    dropped = {"axes_angle_rad": math.asin(min(sin_axes, 1.0))}
    if sin_axes > tolerance:
        refuse(
            f"the joint axes are not parallel: '{joint1.name()}' turns about "
            f"{np.round(a1, 6).tolist()} and '{joint2.name()}' about "
            f"{np.round(a2, 6).tolist()} (world frame, file's zero pose), "
            f"{math.degrees(math.asin(min(sin_axes, 1.0))):.3g} degrees apart",
            f"the planar arm needs parallel axes (within a sine of arm.tolerance = "
            f"{tolerance:g}; raise arm.tolerance to accept the difference)",
        )
    g_W = np.asarray(plant.gravity_field().gravity_vector(), float)
    g_norm = float(np.linalg.norm(g_W))
    if g_norm == 0.0:
        refuse("gravity is zero", "the arm needs gravity in its plane (give arm.gravity)")
    g_in_plane = g_W - (g_W @ a1) * a1
    g_value = float(np.linalg.norm(g_in_plane))
    dropped["gravity_out_of_plane"] = abs(float(g_W @ a1)) / g_norm
    if abs(g_W @ a1) > tolerance * g_norm:
        refuse(
            f"gravity {g_W.tolist()} m/s^2 is not in the arm's plane: "
            f"{math.degrees(math.asin(min(abs(g_W @ a1) / g_norm, 1.0))):.3g} degrees out of "
            f"the plane normal to the joint axis {np.round(a1, 6).tolist()}",
            f"the arm needs gravity in its plane (within a sine of arm.tolerance = "
            f"{tolerance:g}); turn the model, give arm.gravity or raise arm.tolerance",
        )
    up = -g_in_plane / g_value
    horizontal = np.cross(up, a1)

    def plane(v):
        v = np.asarray(v, float)
        return v - (v @ a1) * a1

    def angle(u, v):  # from u to v, counter-clockwise about a1
        return math.atan2(float(np.cross(u, v) @ a1), float(u @ v))

    # -- the links' mass properties (composite bodies), about the world origin
    def mass_properties(bodies, k):
        spatial = plant.CalcSpatialInertia(
            context, plant.world_frame(), [b.index() for b in bodies]
        )
        mass = spatial.get_mass()
        names = ", ".join(f"'{b.name()}'" for b in bodies)
        if not mass > 0.0:
            refuse(f"link {k} (bodies {names}) has no mass", f"the arm needs m{k} > 0")
        com = spatial.get_com()
        inertia = spatial.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
        axial = float(a1 @ inertia @ a1)
        if not axial > 0.0:
            refuse(
                f"link {k} (bodies {names}) has no rotational inertia about the joint axis "
                f"through its centre of mass ({axial:g} kg m^2: a point mass?)",
                f"the arm needs I{k} > 0",
            )
        return mass, com, axial

    m1, com1, inertia1 = mass_properties(link1, 1)
    m2, com2, inertia2 = mass_properties(link2, 2)

    # -- link 1: joint 1 to joint 2
    d12 = plane(o2 - o1)
    l1 = float(np.linalg.norm(d12))
    if l1 <= 1e-12 * max(1.0, float(np.linalg.norm(o2 - o1))):
        refuse(
            f"joint '{joint2.name()}' lies on the axis of joint '{joint1.name()}' (l1 = 0)",
            "the arm needs l1 > 0",
        )
    u1 = d12 / l1

    def on_line(c, u, length, k, line):
        lc = float(c @ u)
        off = float(np.linalg.norm(c - lc * u))
        dropped[f"com{k}_off_line_m"] = off
        dropped[f"com{k}_off_line"] = off / length
        if off > tolerance * length:
            refuse(
                f"the centre of mass of link {k} is {off:.6g} m off the line from {line} "
                f"({off / length:.3g} of the link's {length:.6g} m)",
                f"the planar model puts it on that line (within arm.tolerance = {tolerance:g} "
                f"of the length; raise arm.tolerance to {_raised(off / length)} to take its "
                "projection on the line)",
            )
        if not lc > 0.0:
            refuse(
                f"the centre of mass of link {k} is at {lc:.6g} m along the line from {line}, "
                "not beyond its joint",
                f"the arm needs lc{k} > 0",
            )
        return lc

    lc1 = on_line(plane(com1 - o1), u1, l1, 1, f"joint '{joint1.name()}' to '{joint2.name()}'")

    # -- link 2: joint 2 to the tip (or to its centre of mass)
    c2 = plane(com2 - o2)
    sources = {}
    if tip_frame:
        if not plant.HasFrameNamed(tip_frame):
            refuse(f"no frame named '{tip_frame}'", "arm.tip_frame must name a frame on link 2")
        frame = plant.GetFrameByName(tip_frame)
        if frame.body().index() not in {b.index() for b in link2}:
            refuse(
                f"tip_frame '{tip_frame}' is on body '{frame.body().name()}', not on link 2 "
                f"(bodies {', '.join(repr(b.name()) for b in link2)})",
                "arm.tip_frame must name a frame on link 2",
            )
        tip = plane(frame.CalcPoseInWorld(context).translation() - o2)
        l2_value = float(np.linalg.norm(tip))
        if l2_value <= 1e-12:
            refuse(f"tip_frame '{tip_frame}' lies on joint 2's axis", "the arm needs l2 > 0")
        u2 = tip / l2_value
        lc2 = on_line(c2, u2, l2_value, 2, f"joint '{joint2.name()}' to frame '{tip_frame}'")
        sources["l2"] = f"file (frame '{tip_frame}')"
    else:
        lc2 = float(np.linalg.norm(c2))
        if lc2 <= tolerance * l1:
            refuse(
                "the centre of mass of link 2 lies on the axis of joint 2, which leaves the "
                "link's direction undefined",
                "give arm.tip_frame (a frame on link 2 at its tip)",
            )
        u2 = c2 / lc2
        if l2 is not None:
            l2_value = l2
            sources["l2"] = "argument"
        else:
            reach, role, names = geometry_support(plant, scene_graph, context, link2, u2)
            if reach is None:
                refuse(
                    "link 2 has no geometry to measure its length from",
                    "give arm.l2 (m, joint 2 to the tip) or arm.tip_frame (a frame on link 2 "
                    "at its tip)",
                )
            l2_value = reach - float(o2 @ u2)
            kind = "visual" if role == Role.kIllustration else "collision"
            sources["l2"] = f"file ({kind} geometry's reach along link 2)"
            if not l2_value > 0.0:
                refuse(
                    f"link 2's {kind} geometry does not reach beyond joint 2 along the link",
                    "give arm.l2 (m, joint 2 to the tip) or arm.tip_frame",
                )

    # -- the angle map: q_file = offset + sign * q
    phi = np.array([angle(horizontal, u1), angle(u1, u2)])
    sign = np.array([1.0, 1.0 if a2 @ a1 > 0.0 else -1.0])
    offset = np.array([math.remainder(-s * p, 2 * math.pi) for s, p in zip(sign, phi, strict=True)])
    offset = offset + 0.0  # no -0.0

    # -- motors and damping
    actuators = {}
    for k in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(k))
        actuators[actuator.joint().index()] = actuator
    rotor, gear, inertia_J, actuated = np.zeros(2), np.ones(2), [0.0, 0.0], [False, False]
    for k, joint in enumerate((joint1, joint2)):
        actuator = actuators.get(joint.index())
        given = None if motor_inertia is None else motor_inertia[k]
        if actuator is not None:
            actuated[k] = True
            rotor[k] = actuator.default_rotor_inertia()
            gear[k] = actuator.default_gear_ratio()
        if rotor[k] > 0.0:
            from_file = actuator.default_reflected_inertia()
            if given is not None and not math.isclose(given, from_file, rel_tol=1e-9):
                raise ModelFileError(
                    f"{source}: the file gives joint '{joint.name()}' a reflected motor inertia "
                    f"of {from_file:.6g} kg m^2 (drake:rotor_inertia {rotor[k]:.6g} x "
                    f"drake:gear_ratio {gear[k]:.6g}^2) and arm.motor_inertia[{k}] says "
                    f"{given:.6g}; write null there (the file's value) or make them agree"
                )
            inertia_J[k] = from_file
            sources[f"J{k + 1}"] = "file (drake:rotor_inertia x drake:gear_ratio^2)"
        elif given is not None:
            inertia_J[k] = given
            sources[f"J{k + 1}"] = "argument"
        else:
            refuse(
                f"joint '{joint.name()}' has no drake:rotor_inertia"
                + ("" if actuated[k] else " (no actuator at all)"),
                f"give arm.motor_inertia[{k}] (kg m^2, the motor's inertia reflected through "
                "the gearbox)",
            )
    file_damping = np.array([joint1.default_damping(), joint2.default_damping()])
    b = file_damping if damping is None else np.asarray(damping)
    sources.update(
        {
            f"b{k}": "argument" if damping is not None else "file (link-side joint damping)"
            for k in (1, 2)
        }
    )
    sources.update({"k1": "argument", "k2": "argument"})
    for name in ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2", "g"):
        sources[name] = "file"

    try:
        params = ArmParams(
            m1=m1,
            m2=m2,
            l1=l1,
            l2=l2_value,
            lc1=lc1,
            lc2=lc2,
            I1=inertia1,
            I2=inertia2,
            k1=stiffness[0],
            k2=stiffness[1],
            b1=b[0],
            b2=b[1],
            J1=inertia_J[0],
            J2=inertia_J[1],
            g=g_value,
        )
    except ValueError as exc:
        raise ModelFileError(f"{source}: the extracted parameters are not an arm: {exc}") from None

    # the plane frame P: x horizontal, y = -a1, z up, origin on joint 1's axis
    R_WP = RotationMatrix(np.column_stack([horizontal, -a1, up]))
    arm = ArmModel(
        params=params,
        source=source,
        path=resolve(source, packages),
        joint_names=(joint1.name(), joint2.name()),
        joint_instances=tuple(
            plant.GetModelInstanceName(j.model_instance()) for j in (joint1, joint2)
        ),
        link_bodies=(tuple(b.name() for b in link1), tuple(b.name() for b in link2)),
        offset=offset,
        sign=sign,
        X_WP=RigidTransform(R_WP, o1),
        gravity=g_W,
        actuated=(actuated[0], actuated[1]),
        rotor_inertia=rotor,
        gear_ratio=gear,
        file_damping=file_damping,
        sources=sources,
        dropped=dropped,
        plant=plant,
        scene_graph=scene_graph,
        packages=dict(packages or {}),
    )
    if verify:
        errors = cross_check(arm, samples=20)
        dropped.update({f"model_error_{name}": value for name, value in errors.items()})
        limit = 1e-9 + CROSS_CHECK_FACTOR * tolerance
        if max(errors.values()) > limit:
            raise ModelFileError(
                f"{source}: the extracted ArmParams do not reproduce the file's dynamics "
                f"(relative errors {errors}, limit {limit:g}): the file has a feature the "
                "planar two-link model cannot hold"
            )
    return arm


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def cross_check(
    arm: ArmModel, samples: int = 200, seed: int = 0, speed: float = 6.0
) -> dict[str, float]:
    """The worst relative errors {"M", "Cdq", "G"} (max |a - b| / max |b|) of `model.dynamics`
    with `arm.params` against the file's MultibodyPlant, at `samples` random states
    (q uniform in [-pi, pi]^2, dq in [-speed, speed]^2 rad/s)."""
    rng = np.random.default_rng(seed)
    context = arm.link_context()
    worst = {"M": 0.0, "Cdq": 0.0, "G": 0.0}
    for _ in range(samples):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.uniform(-speed, speed, 2)
        mass, bias, grav = arm.plant_terms(q, dq, context)
        worst["M"] = max(worst["M"], _rel(dyn.mass_matrix(q, arm.params), mass))
        worst["Cdq"] = max(worst["Cdq"], _rel(dyn.coriolis_matrix(q, dq, arm.params) @ dq, bias))
        worst["G"] = max(worst["G"], _rel(dyn.gravity(q, arm.params), grav))
    return worst


def add_plane_arm_links(
    plant: MultibodyPlant, params: ArmParams, model_instance, X_WP: RigidTransform
):
    """The links of `systems.multibody.add_arm_links` hung from the frame X_WP of the
    world (the package's plane frame of an `ArmModel`) instead of the world frame:
    joint axes -y of P, q = 0 along P's x. Returns (body1, body2, joint1, joint2); the
    bodies' frames have the layout that `add_arm_visuals` draws."""
    shoulder = plant.AddFrame(
        FixedOffsetFrame(
            f"{plant.GetModelInstanceName(model_instance)}_plane",
            plant.world_frame(),
            X_WP,
            model_instance,
        )
    )
    return add_arm_links(plant, params, model_instance, parent_frame=shoulder)


def arm_from_spec(spec: ArmSpec) -> tuple[ArmParams, ArmModel | None]:
    """(ArmParams, the ArmModel or None) of a scenario's `arm:` spec: the file's arm for
    `model:`, else the ArmParams fields (or the paper's arm when the spec is empty)."""
    if not spec.model:
        return spec.params(), None
    arm = load_arm_model(spec.model, **spec.load_options())
    return arm.params, arm
