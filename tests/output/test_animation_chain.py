"""The animation of an arm of n joints: its model file's own meshes (visual geometry only),
posed as the dynamics simulate it, the tip markers, a camera that frames the motion, and
the page in headless Chromium."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams, Role

from fjr_drake.model import rigid_body as rb
from fjr_drake.output.animation import (
    CHAIN_DESIRED_COLOUR,
    MESHCAT_FOV,
    animation_html,
    build_chain_scene,
    chain_camera,
    visual_model_text,
    write_animation,
)
from fjr_drake.systems.chain_file import installed_packages, load_chain_model

ROOT = Path(__file__).resolve().parents[2]
PANDA = "package://example-robot-data/robots/panda_description/urdf/panda.urdf"
needs_robots = pytest.mark.skipif(
    "example-robot-data" not in installed_packages(),
    reason="needs example-robot-data (pip install example-robot-data, in the test extra)",
)
#: The scenario's stiffness and motor inertia (scenarios/panda_flexible.yaml): they do not
#: change the drawing.
PANDA_OPTIONS = {"stiffness": 1e4, "motor_inertia": [0.2] * 4 + [0.05] * 3}
#: Two poses of the Panda far apart: the file's "ready" pose and one with the base
#: turned by 1.5 rad, the elbow opened and the wrist turned.
Q_START = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
Q_END = np.array([1.5, -0.3, 0.3, -1.2, 0.3, 1.9, 1.2])


def _meshcat() -> Meshcat:
    return Meshcat(MeshcatParams(host="localhost"))


def _commands(html: str) -> bytes:
    from test_animation_file import meshcat_commands  # the sibling test module

    return meshcat_commands(html)


def _motion(q_start, q_end, n_samples=65, lag=0.05):
    """A synthetic log: one second, rest to rest (smoothstep) from q_start to q_end, the
    motors `lag` rad ahead of the links; the desired angles are the links'."""
    t = np.linspace(0.0, 1.0, n_samples)
    s = t * t * (3.0 - 2.0 * t)
    q = q_start[:, None] + (q_end - q_start)[:, None] * s[None, :]
    n = q.shape[0]
    x = np.vstack([q, q + lag, np.zeros((2 * n, t.size))])
    return t, x, q


@pytest.fixture(scope="module")
def panda():
    return load_chain_model(PANDA, **PANDA_OPTIONS)


#: A 3-joint SDFormat arm with a free base (welded to the world by the loader), a prismatic
#: slide between joints 2 and 3 (welded at 0.04 m), a mesh named by a relative path and a
#: collision box (stripped from the drawing).
SDF = """<?xml version="1.0"?>
<sdf version="1.9">
  <model name="arm">
    <link name="base">{inertial}<visual name="base_box"><geometry><box><size>0.2 0.2 0.1</size>
      </box></geometry></visual></link>
    <link name="l1">{inertial}
      <visual name="l1_mesh"><geometry><mesh><uri>meshes/bar.obj</uri></mesh></geometry></visual>
      <collision name="l1_box"><geometry><box><size>0.1 0.1 0.3</size></box></geometry>
      </collision></link>
    <link name="l2"><pose>0 0 0.3 0 0 0</pose>{inertial}</link>
    <link name="l3"><pose>0 0 0.3 0 0 0</pose>{inertial}</link>
    <link name="l4"><pose>0.4 0 0.3 0 0 0</pose>{inertial}
      <visual name="l4_ball"><geometry><sphere><radius>0.05</radius></sphere></geometry>
      </visual></link>
    <joint name="j1" type="revolute"><parent>base</parent><child>l1</child>
      <axis><xyz>0 0 1</xyz></axis></joint>
    <joint name="j2" type="revolute"><parent>l1</parent><child>l2</child>
      <pose>0 0 0.3 0 0 0</pose><axis><xyz>0 1 0</xyz></axis></joint>
    <joint name="slide" type="prismatic"><parent>l2</parent><child>l3</child>
      <axis><xyz>1 0 0</xyz><limit><lower>-0.1</lower><upper>0.1</upper></limit></axis></joint>
    <joint name="j3" type="revolute"><parent>l3</parent><child>l4</child>
      <pose>0.4 0 0 0 0 0</pose><axis><xyz>0 1 0</xyz></axis></joint>
  </model>
</sdf>
"""
INERTIAL = (
    "<inertial><mass>1.5</mass><inertia><ixx>0.02</ixx><iyy>0.03</iyy><izz>0.015</izz>"
    "<ixy>0.001</ixy><ixz>0</ixz><iyz>0</iyz></inertia><pose>0.1 0.02 0.05 0 0 0</pose>"
    "</inertial>"
)


def write_sdf_arm(folder: Path) -> Path:
    """The SDFormat arm and its mesh in `folder`; returns the .sdf's path."""
    (folder / "meshes").mkdir(parents=True)
    (folder / "meshes" / "bar.obj").write_text(
        "# fjr_drake chain animation test: link 1's bar\n"
        + "".join(
            f"v {x} {y} {z}\n" for x in (-0.02, 0.02) for y in (-0.02, 0.02) for z in (0.0, 0.3)
        )
        + "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
    )
    path = folder / "arm.sdf"
    path.write_text(SDF.format(inertial=INERTIAL))
    return path


@pytest.fixture(scope="module")
def sdf_arm(tmp_path_factory):
    path = write_sdf_arm(tmp_path_factory.mktemp("sdf_arm"))
    return load_chain_model(
        path, stiffness=500.0, motor_inertia=0.1, joints=["j1", "j2", "j3"], weld={"slide": 0.04}
    )


def test_the_visual_text_has_no_collisions_and_absolute_paths(tmp_path):
    urdf = tmp_path / "robots" / "a.urdf"
    urdf.parent.mkdir()
    urdf.write_text(
        textwrap.dedent("""\
        <robot name="a"><link name="l">
          <visual><geometry><mesh filename="../meshes/l.obj"/></geometry></visual>
          <visual><geometry><mesh filename="package://p/l.dae" scale="1 1 1"/></geometry></visual>
          <collision><geometry><mesh filename="../meshes/l.stl"/></geometry></collision>
          <collision name="c2"/>
        </link></robot>
        """)
    )
    text, kind = visual_model_text(urdf)
    assert kind == "urdf"
    assert "<collision" not in text and "l.stl" not in text
    assert f'filename="{(tmp_path / "meshes" / "l.obj").resolve().as_uri()}"' in text
    assert 'filename="package://p/l.dae"' in text  # a URL resolves through the package map
    assert text.count("<visual>") == 2
    sdf = tmp_path / "b.sdf"
    sdf.write_text("<sdf><model name='b'><link name='l'><visual name='v'><geometry><mesh>"
                   "<uri>m/b.obj</uri></mesh></geometry></visual><collision name='c'>"
                   "<geometry><box><size>1 1 1</size></box></geometry></collision>"
                   "</link></model></sdf>")  # fmt: skip
    text, kind = visual_model_text(sdf)
    assert kind == "sdf" and "<collision" not in text
    assert f"<uri>{(tmp_path / 'm' / 'b.obj').resolve().as_uri()}</uri>" in text
    assert visual_model_text(tmp_path / "c.xml") is None  # MJCF: parsed as it is


def _check_scene_is_the_simulated_arm(chain, n_draws=8):
    """The drawing's plant, at random angles of the chain's joints (the others where the
    scene welds them), has the mass matrix and gravity torques of the chain the dynamics
    use: same joints, same welds, same base; and it holds the file's visuals only."""
    scene = build_chain_scene(chain, _meshcat())
    plant = scene.plant
    context = plant.CreateDefaultContext()
    joints = [plant.GetJointByName(name) for name in chain.joint_names]
    v_index = [j.velocity_start() for j in joints]
    for actuator in plant.GetJointActuatorIndices():  # rotor inertia belongs to the motors
        plant.get_joint_actuator(actuator).SetRotorInertia(context, 0.0)
    rng = np.random.default_rng(7)
    for _ in range(n_draws):
        q = rng.uniform(-np.pi, np.pi, chain.n)
        scene.set_angles(context, q)
        M = plant.CalcMassMatrix(context)[np.ix_(v_index, v_index)]
        G = -plant.CalcGravityGeneralizedForces(context)[v_index]
        np.testing.assert_allclose(
            M, rb.mass_matrix(q, chain.params).astype(float), rtol=1e-9, atol=1e-12
        )
        np.testing.assert_allclose(
            G, rb.gravity(q, chain.params).astype(float), rtol=1e-9, atol=1e-9
        )
    return scene


@needs_robots
def test_the_panda_scene_is_the_simulated_arm_with_its_visuals_only(panda):
    scene = _check_scene_is_the_simulated_arm(panda)
    sg_inspector = _inspector(scene)
    text = Path(panda.path).read_text()
    assert sg_inspector.NumGeometriesWithRole(Role.kIllustration) == text.count("<visual>")
    assert sg_inspector.NumGeometriesWithRole(Role.kProximity) == 0
    # the markers sit between the fingers: the file's tool-centre frame, found from link 7
    assert scene.tip.name() == "panda_hand_tcp"


def test_an_sdformat_arm_with_a_free_base_and_a_welded_slide(sdf_arm):
    assert sdf_arm.base_welded and sdf_arm.welded == {"slide": 0.04}
    scene = _check_scene_is_the_simulated_arm(sdf_arm)
    assert _inspector(scene).NumGeometriesWithRole(Role.kProximity) == 0
    assert scene.tip.body().name() == "l4"
    html = animation_html(*_motion(np.zeros(3), np.array([1.0, 0.5, -0.5]), 9), None, sdf_arm)
    commands = _commands(html)
    assert b"# fjr_drake chain animation test: link 1's bar" in commands  # the .obj itself
    assert b"/drake/visualizer/arm/l1/arm/l1_mesh" in commands
    assert b"l1_box" not in commands


def _inspector(scene):
    from pydrake.geometry import SceneGraph

    graphs = [s for s in scene.diagram.GetSystems() if isinstance(s, SceneGraph)]
    return graphs[0].model_inspector()


def test_the_camera_frames_every_point():
    rng = np.random.default_rng(3)
    points = rng.normal([0.3, 0.1, 0.5], 0.4, size=(200, 3))
    camera, target = chain_camera(points, margin=0.0)
    axis = (target - camera) / np.linalg.norm(target - camera)
    for p in points:
        d = p - camera
        angle = math.acos(np.clip(d @ axis / np.linalg.norm(d), -1.0, 1.0))
        assert angle < MESHCAT_FOV / 2.0  # inside the vertical field of view
    # and not much farther than needed: the bounding sphere fills the view's height
    radius = np.max(np.linalg.norm(points - target, axis=1))
    assert np.linalg.norm(camera - target) == pytest.approx(radius / math.sin(MESHCAT_FOV / 2))


@needs_robots
def test_the_panda_html_holds_its_meshes_the_markers_and_the_camera(panda):
    html = animation_html(*_motion(Q_START, Q_END), None, panda)
    commands = _commands(html)
    for link in range(8):
        assert f"/drake/visualizer/panda/panda_link{link}/".encode() in commands
    assert b"COLLADA" in commands  # the file's .dae meshes, inlined
    assert b".stl" not in commands  # no collision mesh
    assert b"/fjr/desired_tip" in commands and b"/fjr/motor_tip" in commands
    assert b"set_target" in commands  # the camera's target
    assert b"animation" in commands  # the recording
    assert not re.search(r"<script[^>]*\bsrc=", html)  # standalone


def test_a_run_of_n_joints_needs_its_model_file(tmp_path):
    run = tmp_path / "run.npz"
    t, x, q = _motion(np.zeros(3), np.ones(3), 5)
    np.savez(run, t=t, x=x, q_desired=q, params='{"plant": {"mass": [1, 1, 1]}}')
    with pytest.raises(ValueError, match=r"arm\.model"):
        write_animation(run, tmp_path / "a.html")


def _green_pixels(image):
    """Pixels of the see-through green desired-tip marker (its colour over the grey scene)."""
    r, g, b = (image[:, :, k] for k in range(3))
    return np.argwhere((g > r + 40) & (g > b + 40))


@needs_robots
@pytest.mark.browser
def test_the_panda_animation_plays_in_chromium(panda, tmp_path):
    from PIL import Image
    from test_animation import screenshot  # the sibling test module

    assert CHAIN_DESIRED_COLOUR[1] > CHAIN_DESIRED_COLOUR[0] + 0.4  # what _green_pixels finds
    html = write_animation_of(panda, tmp_path)
    assert html.stat().st_size > 5_000_000  # the Panda's meshes
    shots = {}
    # virtual ms: just after the page loads (the motion's start), and after its end (1 s)
    for name, virtual_ms in (("early", 100), ("late", 3_000)):
        png = tmp_path / f"{name}.png"
        screenshot(html, png, tmp_path / f"profile_{name}", virtual_ms=virtual_ms)
        shots[name] = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    for image in shots.values():
        assert image.shape == (600, 800, 3)
        background = image[300, 5]  # the left edge at mid-height: the backdrop
        assert np.count_nonzero(np.abs(image - background).sum(axis=2) > 30) > 5000
    # the early pose has the tip in view, and the arm moved between the two
    assert len(_green_pixels(shots["early"])) > 50
    changed = np.abs(shots["early"] - shots["late"]).sum(axis=2) > 30
    assert np.count_nonzero(changed) > 5000


def write_animation_of(chain, folder):
    """The synthetic motion saved as a run's log and animated by `write_animation`."""
    t, x, q = _motion(Q_START, Q_END)
    run = folder / "runs" / "proposed_panda.npz"
    run.parent.mkdir(parents=True)
    np.savez(run, t=t, x=x, q_desired=q, params='{"plant": {}}')
    return write_animation(run, folder / "animation.html", arm=chain)


def _fjr(*args, cwd=ROOT):
    proc = subprocess.run(
        [sys.executable, "-m", "fjr_drake.cli", *map(str, args)],
        cwd=cwd,
        env={**os.environ, "MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_fjr_run_html_on_an_arm_of_three_joints(tmp_path):
    """`fjr run --html` on a chain scenario draws the file's arm (the design of this small
    arm takes a few seconds, cached after)."""
    model = write_sdf_arm(tmp_path / "arm")
    scenario = tmp_path / "sdf3.yaml"
    scenario.write_text(
        textwrap.dedent(f"""\
        name: sdf3
        arm:
          model: {model}
          joints: [j1, j2, j3]
          weld: {{slide: 0.04}}
          stiffness: 500.0
          motor_inertia: 0.1
        trajectory: {{q0: [0.0, 0.3, -0.3], qf: [0.5, 0.6, 0.2], duration: 2.0}}
        t_end: 0.1
        """)
    )
    out = tmp_path / "o"
    stdout = _fjr("run", "--scenario", scenario, "--out", out, "--html")
    assert "animation.html" in stdout
    commands = _commands((out / "animation.html").read_text())
    assert b"# fjr_drake chain animation test: link 1's bar" in commands
    assert b"/fjr/desired_tip" in commands


@needs_robots
@pytest.mark.slow  # the Panda's design: ~3.5 min on a cold cache, 2 loaded cores
def test_fjr_run_html_on_the_shipped_panda(tmp_path):
    out = tmp_path / "o"
    scenario = ROOT / "scenarios" / "panda_flexible.yaml"
    _fjr("run", "--scenario", scenario, "--out", out, "--t-end", "0.2", "--html")
    commands = _commands((out / "animation.html").read_text())
    assert b"/drake/visualizer/panda/panda_link7/" in commands and b"COLLADA" in commands
