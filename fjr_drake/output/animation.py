"""A Meshcat animation of a saved run, exported as one standalone HTML file.

The arm is drawn from a MultibodyPlant + SceneGraph model of the two links
(`systems.multibody.add_arm_links` with `add_arm_visuals`), in three model
instances that share the link geometry:

- "arm": the links at the logged link angles q (solid, blue and orange);
- "motor": a thin dark-grey arm, drawn in front, at the motor angles theta,
  i.e. where the links would be if the joints were rigid; its angle to the
  link it lies on is the spring deflection theta - q (0.8 degrees holding
  the arm against gravity, about 4 degrees during the disturbance pulse);
- "desired": a small green marker at the desired tip position, at q_d.

When the arm came from a URDF/SDFormat file (`systems.arm_file.ArmModel`, passed as
`arm=`), "arm" is the file's own model, parsed again with its visual geometry
(meshes, colours) and posed through the file's angle map, q_file = offset + sign * q;
the motor-angle arm and the desired-tip marker hang from the package's plane frame
of that file (`ArmModel.X_WP`), drawn in front of the file's geometry, and the
camera looks at that plane from the side joint 1's axis points to. No pedestal:
the file draws its own base.

An arm of n joints (`systems.chain_file.ChainModel`, passed as `arm=`) is drawn by
`build_chain_scene` from its model file's visual geometry alone: the file's text with its
`<collision>` elements removed (Drake then reads no collision mesh) and its relative mesh
paths made absolute, parsed into a MultibodyPlant + SceneGraph; the free base welded to
the world and the other movable joints held where the `ChainModel` holds them, so that
the drawing is the arm the dynamics simulate. Each frame poses the chain's joints at the
logged q; two spheres mark the tip (`chain_tip_frame`): green at the desired tip
(forward kinematics of q_d), dark grey at the tip the motors command (forward kinematics
of theta, where the tip would be with rigid joints). The camera is 3D, placed by
`chain_camera` to frame every body the motion sweeps.

The animation replays a run's logs (`runs/*.npz`, `SimResult.save_npz`): for
each frame (64 per second) the nearest logged sample is set as the plant's
positions and published to Meshcat, which records it. Nothing is simulated
again. `meshcat.StaticHtml()` then holds the scene, the recording and the
three.js viewer in one file that a browser opens from disk, with no server
and no network. The two-link arm's camera is Meshcat's 2D mode, looking at the x-z plane
of the arm (gravity down the page).
"""

from __future__ import annotations

import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Meshcat, MeshcatParams, MeshcatVisualizer, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import DiagramBuilder

from fjr_drake.errors import ModelFileError
from fjr_drake.model.params import ArmParams
from fjr_drake.systems.arm_file import ArmModel, add_plane_arm_links
from fjr_drake.systems.chain_file import ChainModel
from fjr_drake.systems.model_file import is_url, make_parser, parse_into
from fjr_drake.systems.multibody import add_arm_links, add_arm_visuals

__all__ = [
    "FRAMES_PER_SECOND",
    "LINK_COLOURS",
    "ArmScene",
    "ChainScene",
    "animation_html",
    "build_chain_scene",
    "build_file_scene",
    "build_scene",
    "chain_camera",
    "chain_tip_frame",
    "frame_indices",
    "record_animation",
    "record_chain_animation",
    "visual_model_text",
    "write_animation",
]

FRAMES_PER_SECOND = 64.0
#: RGBA of the links (link 1, link 2), of the motor-angle arm, and of the desired-tip marker.
LINK_COLOURS = ((0.12, 0.47, 0.71, 1.0), (1.0, 0.5, 0.05, 1.0))
MOTOR_COLOUR = (0.15, 0.15, 0.15, 0.8)
#: m: bar widths of the links and of the motor-angle arm; the latter is drawn this far in
#: front of the links (towards the camera, along -y).
LINK_WIDTH, MOTOR_WIDTH, MOTOR_IN_FRONT = 0.04, 0.012, 0.05
DESIRED_COLOUR = (0.17, 0.63, 0.17, 1.0)
PEDESTAL_COLOUR = (0.55, 0.55, 0.55, 1.0)
#: m: the pedestal's box (x, y, z) under the shoulder, and how far behind the arm it is.
PEDESTAL, PEDESTAL_BEHIND = (0.12, 0.02, 0.08), 0.05


#: m: how far in front of the camera's nearest geometry the 2D camera stands.
CAMERA_DISTANCE = 1.0


@dataclass
class ArmScene:
    """The three arms in one MultibodyPlant, drawn by a MeshcatVisualizer."""

    diagram: object
    plant: object
    instances: dict  # "arm", "motor", "desired" -> ModelInstanceIndex
    meshcat: Meshcat
    #: the 2D camera's pose in the world (it looks along its +y)
    camera: RigidTransform = field(
        default_factory=lambda: RigidTransform([0.0, -CAMERA_DISTANCE, 0.0])
    )
    arm_model: ArmModel | None = None  # the file of the "arm", if it came from one

    def set_angles(self, plant_context, name: str, q) -> None:
        """Pose the arm `name` ("arm", "motor", "desired") at the package's angles q."""
        if name == "arm" and self.arm_model is not None:
            self.arm_model.set_file_angles(self.plant, plant_context, q)
        else:
            self.plant.SetPositions(plant_context, self.instances[name], q)


def build_scene(params: ArmParams, meshcat: Meshcat, arm: ArmModel | None = None) -> ArmScene:
    """The scene for `params` (the true plant's link lengths), drawn in `meshcat`; with
    `arm`, the file's own geometry for the links (`build_file_scene`)."""
    if arm is not None:
        return build_file_scene(arm, params, meshcat)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    instances = {}
    for name in ("arm", "motor", "desired"):
        instances[name] = plant.AddModelInstance(name)
        bodies = add_arm_links(plant, params, instances[name])[:2]
        if name == "arm":
            add_arm_visuals(plant, bodies, params, LINK_COLOURS, LINK_WIDTH)
        elif name == "motor":
            add_arm_visuals(
                plant, bodies, params, (MOTOR_COLOUR,) * 2, MOTOR_WIDTH, y=-MOTOR_IN_FRONT
            )
        else:  # the desired tip only
            plant.RegisterVisualGeometry(
                bodies[1],
                RigidTransform([params.l2, 0.0, 0.0]),
                Sphere(0.025),
                "desired_tip",
                np.asarray(DESIRED_COLOUR),
            )
    # the pedestal of the shoulder, behind the arm
    plant.RegisterVisualGeometry(
        plant.world_body(),
        RigidTransform([0.0, PEDESTAL_BEHIND, -PEDESTAL[2] / 2.0]),
        Box(*PEDESTAL),
        "pedestal",
        np.asarray(PEDESTAL_COLOUR),
    )
    plant.Finalize()
    MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    return ArmScene(builder.Build(), plant, instances, meshcat)


def build_file_scene(arm: ArmModel, params: ArmParams, meshcat: Meshcat) -> ArmScene:
    """The scene of an arm from a model file: the file's visuals at the link angles, and
    the motor-angle arm and the desired tip (lengths from `params`) in the file's plane."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    file_instances = parse_into(plant, scene_graph, arm.source, arm.packages)
    near = arm.depth_extent()[0]  # the file's geometry nearest the camera, y of P
    # the markers grow with the arm (the paper's arm reaches 0.6 m)
    scale = max(1.0, (params.l1 + params.l2) / 0.6)
    front = near - MOTOR_IN_FRONT * scale
    instances = {"arm": file_instances[0]}
    for name in ("motor", "desired"):
        instances[name] = plant.AddModelInstance(f"fjr_{name}")
        bodies = add_plane_arm_links(plant, params, instances[name], arm.X_WP)[:2]
        if name == "motor":
            width = MOTOR_WIDTH * scale
            add_arm_visuals(plant, bodies, params, (MOTOR_COLOUR,) * 2, width, y=front)
        else:
            plant.RegisterVisualGeometry(
                bodies[1],
                RigidTransform([params.l2, front, 0.0]),
                Sphere(0.025 * scale),
                "desired_tip",
                np.asarray(DESIRED_COLOUR),
            )
    plant.Finalize()
    MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    camera = arm.X_WP @ RigidTransform([0.0, near - CAMERA_DISTANCE, 0.0])
    return ArmScene(builder.Build(), plant, instances, meshcat, camera, arm)


# --------------------------------------------------------------------------
# An arm of n joints from a model file
# --------------------------------------------------------------------------

#: The model file formats whose text `visual_model_text` edits (Drake's parser suffixes).
_VISUAL_FORMATS = {".urdf": "urdf", ".sdf": "sdf"}
_COLLISION = re.compile(r"<collision\b[^>]*?/>|<collision\b.*?</collision>", re.S)
#: A file reference in the text: URDF's filename="..." (meshes, textures), SDFormat's <uri>.
_URDF_FILE = re.compile(r"""(\bfilename\s*=\s*)(["'])(.*?)\2""")
_SDF_URI = re.compile(r"(<uri>\s*)(.*?)(\s*</uri>)", re.S)
#: m: the markers' radii (the desired tip is drawn larger and see-through, so that the
#: motor-angle tip shows inside it: the two differ by the springs' deflection, mm).
CHAIN_DESIRED_RADIUS, CHAIN_MOTOR_RADIUS = 0.035, 0.02
CHAIN_DESIRED_COLOUR = (0.17, 0.63, 0.17, 0.5)
#: Meshcat's perspective camera (three.js, meshcat.js): 75 degrees of vertical field of view.
MESHCAT_FOV = math.radians(75.0)
#: The camera's direction from the arm (world frame, z up): in front (+x), to the right
#: (-y) and above, the usual oblique view of an arm that reaches along +x.
CHAIN_VIEW = np.array([1.0, -1.0, 0.6])
#: m: added to the swept bodies' bounding sphere for the links' thickness (a body's frame
#: sits on its joint axis; the Panda's links are ~0.12 m across).
CHAIN_BODY_MARGIN = 0.15


def _absolute(reference: str, folder: Path) -> str:
    """A file reference of the model file as a file:// URL (Drake refuses a bare path,
    even an absolute one, in SDFormat text parsed from a string); URLs as they are."""
    if not reference or is_url(reference) or "://" in reference:
        return reference
    return (folder / reference).resolve().as_uri()


def visual_model_text(path: str | Path) -> tuple[str, str] | None:
    """(text, format) of the model file `path` with its `<collision>` elements removed
    and its file paths made file:// URLs (Drake parses the text from a string, which has
    no folder to resolve a relative path from); None for a format this does not edit
    (then the file is parsed as it is)."""
    path = Path(path)
    kind = _VISUAL_FORMATS.get(path.suffix.lower())
    if kind is None:
        return None
    text = _COLLISION.sub("", path.read_text())
    folder = path.parent
    if kind == "urdf":
        text = _URDF_FILE.sub(lambda m: m[1] + m[2] + _absolute(m[3], folder) + m[2], text)
    else:
        text = _SDF_URI.sub(lambda m: m[1] + _absolute(m[2], folder) + m[3], text)
    return text, kind


def _parse_visuals(plant, scene_graph, chain: ChainModel) -> None:
    """The chain's model file, visual geometry only, into `plant` and `scene_graph`.
    Drake's warnings of tags it ignores were reported when the arm was loaded."""
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    drake_log.setLevel(logging.ERROR)
    try:
        edited = visual_model_text(chain.path)
        if edited is None:
            parse_into(plant, scene_graph, chain.source, chain.packages)
            return
        parser = make_parser(plant, scene_graph, chain.packages)
        try:
            parser.AddModelsFromString(*edited)
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelFileError(
                f"{chain.source}: Drake's parser refused its visuals: {first}"
            ) from None
    finally:
        drake_log.setLevel(level)


def _weld_free_base(plant, first_joint) -> None:
    """Weld the chain's root to the world where the file puts it, as `systems.chain_file`
    does for the dynamics, when the file leaves it free."""
    inboard = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        inboard[joint.child_body().index()] = joint
    root = first_joint.parent_body()
    while root.index() in inboard:
        root = inboard[root.index()].parent_body()
    if root.index() != plant.world_body().index():
        plant.WeldFrames(plant.world_frame(), root.body_frame())


def chain_tip_frame(plant, last_joint, tip_frame: str | None = None):
    """The frame the markers show: `tip_frame` (the scenario's `arm.tip_frame`) if given,
    else the body farthest out along fixed joints from the last joint's child (the
    Panda's panda_hand_tcp, between its fingers): a welded finger does not count."""
    if tip_frame:
        if not plant.HasFrameNamed(tip_frame):
            raise ModelFileError(f"arm.tip_frame: the file has no frame '{tip_frame}'")
        return plant.GetFrameByName(tip_frame)
    fixed = [plant.get_joint(i) for i in plant.GetJointIndices()]
    fixed = [j for j in fixed if j.num_positions() == 0]
    body, frontier = last_joint.child_body(), [last_joint.child_body()]
    while frontier:
        body = frontier[0]
        frontier = [j.child_body() for b in frontier for j in fixed if j.parent_body() == b]
    return body.body_frame()


@dataclass
class ChainScene:
    """An n-joint arm's model file, visual geometry only, drawn by a MeshcatVisualizer."""

    diagram: object
    plant: object
    chain: ChainModel
    positions: np.ndarray  # the plant's positions, the other joints at their weld values
    q_index: np.ndarray  # where the chain's joints' angles sit in them
    tip: object  # the Frame the markers show

    def set_angles(self, plant_context, q) -> None:
        """Pose the chain's joints at q, every other joint where it is welded."""
        positions = self.positions.copy()
        positions[self.q_index] = q
        self.plant.SetPositions(plant_context, positions)

    def tip_position(self, plant_context, q) -> np.ndarray:
        """The tip's position in the world with the chain at q."""
        self.set_angles(plant_context, q)
        return self.tip.CalcPoseInWorld(plant_context).translation()


def build_chain_scene(
    chain: ChainModel, meshcat: Meshcat, tip_frame: str | None = None
) -> ChainScene:
    """The scene of the n-joint arm `chain`: its file's visuals (module docstring) in a
    MultibodyPlant + SceneGraph, drawn in `meshcat`."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    _parse_visuals(plant, scene_graph, chain)
    joints = [plant.GetJointByName(name) for name in chain.joint_names]
    _weld_free_base(plant, joints[0])
    plant.Finalize()
    MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    positions = plant.GetDefaultPositions()
    for name, value in chain.welded.items():
        positions[plant.GetJointByName(name).position_start()] = value
    q_index = np.array([j.position_start() for j in joints])
    tip = chain_tip_frame(plant, joints[-1], tip_frame)
    return ChainScene(builder.Build(), plant, chain, positions, q_index, tip)


def chain_camera(points, view=CHAIN_VIEW, margin: float = CHAIN_BODY_MARGIN):
    """(camera position, target) in the world that frame `points` (k, 3), the bodies'
    origins over the motion: the camera looks along -`view` at the centre of their
    bounding box, far enough that their bounding sphere, grown by `margin` for the
    links' thickness, fits Meshcat's vertical field of view."""
    points = np.asarray(points, float).reshape(-1, 3)
    target = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = float(np.max(np.linalg.norm(points - target, axis=1))) + margin
    distance = radius / math.sin(MESHCAT_FOV / 2.0)
    view = np.asarray(view, float)
    return target + distance * view / np.linalg.norm(view), target


def record_chain_animation(
    t,
    x,
    q_desired,
    chain: ChainModel,
    meshcat: Meshcat,
    fps: float = FRAMES_PER_SECOND,
    tip_frame: str | None = None,
) -> int:
    """Record the logged motion of the n-joint arm `chain` (t (N,), x (4n, N), q_desired
    (n, N)) into `meshcat`'s recording and publish it; returns the number of frames."""
    scene = build_chain_scene(chain, meshcat, tip_frame)
    x, q_desired = np.asarray(x, float), np.asarray(q_desired, float)
    n = chain.n
    if x.shape[0] != 4 * n or q_desired.shape[0] != n:
        raise ValueError(
            f"the run logs {x.shape[0] // 4} joints and the arm's model file has {n}: "
            "animate the run with the scenario it was run with"
        )
    context = scene.diagram.CreateDefaultContext()
    plant_context = scene.plant.GetMyMutableContextFromRoot(context)
    times, idx = frame_indices(t, fps)
    markers = {
        "/fjr/desired_tip": (CHAIN_DESIRED_RADIUS, CHAIN_DESIRED_COLOUR, q_desired),
        "/fjr/motor_tip": (CHAIN_MOTOR_RADIUS, MOTOR_COLOUR, x[n : 2 * n]),
    }
    for path, (radius, colour, _) in markers.items():
        meshcat.SetObject(path, Sphere(radius), Rgba(*colour))
    bodies = [scene.plant.get_body(BodyIndex(i)) for i in range(scene.plant.num_bodies())]
    swept = []
    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    for time, k in zip(times, idx, strict=True):
        context.SetTime(float(time))
        for path, (_, _, angles) in markers.items():
            tip = scene.tip_position(plant_context, angles[:, k])
            meshcat.SetTransform(path, RigidTransform(tip), time_in_recording=float(time))
        scene.set_angles(plant_context, x[:n, k])
        swept += [b.EvalPoseInWorld(plant_context).translation() for b in bodies]
        scene.diagram.ForcedPublish(context)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    for path, (_, _, angles) in markers.items():  # the scene before it plays: frame 0
        meshcat.SetTransform(path, RigidTransform(scene.tip_position(plant_context, angles[:, 0])))
    meshcat.SetCameraPose(*chain_camera(swept))
    return len(times)


def frame_indices(t: np.ndarray, fps: float = FRAMES_PER_SECOND) -> tuple[np.ndarray, np.ndarray]:
    """(frame times, index of the nearest log sample of each), frames from t[0] to t[-1]."""
    t = np.asarray(t, float)
    times = np.arange(t[0], t[-1] + 0.5 / fps, 1.0 / fps)
    idx = np.clip(np.searchsorted(t, times), 0, t.size - 1)
    prev = np.clip(idx - 1, 0, t.size - 1)
    idx = np.where(np.abs(t[prev] - times) <= np.abs(t[idx] - times), prev, idx)
    return times, idx


def record_animation(
    t,
    x,
    q_desired,
    params: ArmParams,
    meshcat: Meshcat,
    fps: float = FRAMES_PER_SECOND,
    arm: ArmModel | None = None,
) -> int:
    """Record the logged motion (t (N,), x (8, N), q_desired (2, N)) into `meshcat`'s
    recording and publish it; returns the number of frames. With `arm`, the links are
    drawn with that model file's own geometry."""
    scene = build_scene(params, meshcat, arm)
    # Meshcat fits the height and widens the view to the right for the window's
    # aspect: a 4:3 x-range centres the arm in a 4:3 window.
    reach = params.l1 + params.l2 + 0.1
    meshcat.Set2dRenderMode(
        X_WC=scene.camera,
        xmin=-4.0 / 3.0 * reach,
        xmax=4.0 / 3.0 * reach,
        ymin=-reach,
        ymax=reach,
    )
    context = scene.diagram.CreateDefaultContext()
    plant_context = scene.plant.GetMyMutableContextFromRoot(context)
    x = np.asarray(x, float)
    q_desired = np.asarray(q_desired, float)
    times, idx = frame_indices(t, fps)
    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    for time, k in zip(times, idx, strict=True):
        context.SetTime(float(time))
        for name, q in (("arm", x[0:2, k]), ("motor", x[2:4, k]), ("desired", q_desired[:, k])):
            scene.set_angles(plant_context, name, q)
        scene.diagram.ForcedPublish(context)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return len(times)


def animation_html(
    t, x, q_desired, params: ArmParams | None, arm=None, tip_frame: str | None = None
) -> str:
    """The standalone HTML of the animation of one run: with `arm` an `ArmModel`, the two
    links drawn with that model file's geometry; with a `ChainModel`, its n joints
    (`record_chain_animation`, `params` unused; `tip_frame` the markers' frame). The
    Meshcat server it needs (a private one, on localhost, on a free port) is gone when
    this returns."""
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    drake_log.setLevel(logging.WARNING)  # not the "Meshcat listening at ..." line
    try:
        meshcat = Meshcat(MeshcatParams(host="localhost"))
    finally:
        drake_log.setLevel(level)
    if isinstance(arm, ChainModel):
        record_chain_animation(t, x, q_desired, arm, meshcat, tip_frame=tip_frame)
    else:
        record_animation(t, x, q_desired, params, meshcat, arm=arm)
    return meshcat.StaticHtml()


def write_animation(
    run_npz: str | Path,
    out_html: str | Path,
    arm: ArmModel | ChainModel | None = None,
    tip_frame: str | None = None,
) -> Path:
    """The animation of the saved run `run_npz` as the standalone HTML file `out_html`;
    `arm` is the model file the run's arm came from (`sim.arm.arm_model`): an `ArmModel`
    draws the two links with the file's geometry, a `ChainModel` (required for a run of
    n joints) the chain's; `tip_frame` (the scenario's `arm.tip_frame`) is where a
    chain's markers sit."""
    with np.load(run_npz) as data:
        t, x, q_desired = data["t"], data["x"], data["q_desired"]
        plant = json.loads(str(data["params"]))["plant"]
    if t.size < 2:
        raise ValueError(f"{run_npz}: the run has fewer than 2 logged samples to animate")
    if isinstance(arm, ChainModel):
        params = None
    elif x.shape[0] != 8:
        raise ValueError(
            f"{run_npz}: the run's arm has {x.shape[0] // 4} joints; its animation needs the "
            "arm's model file (the scenario's arm.model)"
        )
    else:
        params = ArmParams(**plant)
    out_html = Path(out_html)
    out_html.parent.mkdir(parents=True, exist_ok=True)
    out_html.write_text(animation_html(t, x, q_desired, params, arm, tip_frame))
    return out_html
