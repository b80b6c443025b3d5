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

The animation replays a run's logs (`runs/*.npz`, `SimResult.save_npz`): for
each frame (64 per second) the nearest logged sample is set as the plant's
positions and published to Meshcat, which records it. Nothing is simulated
again. `meshcat.StaticHtml()` then holds the scene, the recording and the
three.js viewer in one file that a browser opens from disk, with no server
and no network. The camera is Meshcat's 2D mode, looking at the x-z plane
of the arm (gravity down the page).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Meshcat, MeshcatParams, MeshcatVisualizer, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from fjr_drake.model.params import ArmParams
from fjr_drake.systems.arm_file import ArmModel, add_plane_arm_links, parse_into
from fjr_drake.systems.multibody import add_arm_links, add_arm_visuals

__all__ = [
    "FRAMES_PER_SECOND",
    "LINK_COLOURS",
    "ArmScene",
    "animation_html",
    "build_file_scene",
    "build_scene",
    "frame_indices",
    "record_animation",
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


def animation_html(t, x, q_desired, params: ArmParams, arm: ArmModel | None = None) -> str:
    """The standalone HTML of the animation of one run (with `arm`, drawn with that model
    file's geometry). The Meshcat server it needs (a private one, on localhost, on a
    free port) is gone when this returns."""
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    drake_log.setLevel(logging.WARNING)  # not the "Meshcat listening at ..." line
    try:
        meshcat = Meshcat(MeshcatParams(host="localhost"))
    finally:
        drake_log.setLevel(level)
    record_animation(t, x, q_desired, params, meshcat, arm=arm)
    return meshcat.StaticHtml()


def write_animation(run_npz: str | Path, out_html: str | Path, arm: ArmModel | None = None) -> Path:
    """The animation of the saved run `run_npz` as the standalone HTML file `out_html`;
    with `arm` (the model file the run's arm came from), the links are the file's own
    geometry."""
    with np.load(run_npz) as data:
        t, x, q_desired = data["t"], data["x"], data["q_desired"]
        params = ArmParams(**json.loads(str(data["params"]))["plant"])
    if t.size < 2:
        raise ValueError(f"{run_npz}: the run has fewer than 2 logged samples to animate")
    out_html = Path(out_html)
    out_html.parent.mkdir(parents=True, exist_ok=True)
    out_html.write_text(animation_html(t, x, q_desired, params, arm))
    return out_html
