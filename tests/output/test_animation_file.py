"""The animation of an arm from a model file: the file's own geometry, through its angle map."""

from __future__ import annotations

import base64
import re
import textwrap

import numpy as np
import pytest

from fjr_drake.output.animation import animation_html, build_file_scene
from fjr_drake.systems.arm_file import load_arm_model

ACROBOT = "package://drake/examples/acrobot/Acrobot.urdf"
#: the Acrobot's visuals in the file: red (upper), blue (lower) and green (base)
RED, BLUE = (1.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0)


@pytest.fixture(scope="module")
def acrobot():
    return load_arm_model(ACROBOT, stiffness=[1400.0, 2000.0], motor_inertia=[0.3, 0.1])


def _motion(q_final, n=65):
    """A second of motion from the hanging pose to `q_final`, motors 0.1 rad ahead."""
    t = np.linspace(0.0, 1.0, n)
    start = np.array([-np.pi / 2, 0.0])
    q = start[:, None] + (np.asarray(q_final) - start)[:, None] * t[None, :]
    x = np.vstack([q, q + 0.1, np.zeros((4, n))])
    return t, x, q


def meshcat_commands(html: str) -> bytes:
    """The scene commands a StaticHtml file holds (base64 msgpack), decoded and joined."""
    chunks = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return b"\n".join(base64.b64decode(chunk) for chunk in chunks)


def test_the_html_draws_the_files_geometry(acrobot):
    html = animation_html(*_motion([0.0, np.pi / 2]), acrobot.params, arm=acrobot)
    commands = meshcat_commands(html)
    for path in (
        b"/drake/visualizer/Acrobot/base_link/Acrobot/Box",
        b"/drake/visualizer/Acrobot/upper_link/Acrobot/Cylinder",
        b"/drake/visualizer/Acrobot/lower_link/Acrobot/Cylinder",
        b"/drake/visualizer/fjr_motor/link1/fjr_motor/link1_bar",
        b"/drake/visualizer/fjr_desired/link2/fjr_desired/desired_tip",
    ):
        assert path in commands, path
    assert b"CylinderGeometry" in commands
    assert b"pedestal" not in commands  # the file draws its own base
    # the package's boxes are not drawn for the links themselves
    assert b"/drake/visualizer/arm/" not in commands


def test_the_html_holds_a_files_mesh(tmp_path):
    (tmp_path / "bar.obj").write_text(
        "# fjr_drake animation test: link b's bar\n"
        + "".join(
            f"v {x} {y} {z}\n" for x in (-0.02, 0.4) for y in (-0.02, 0.02) for z in (-0.02, 0.02)
        )
        + "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
    )
    inertial = (
        "<inertial><pose>{x} 0 0 0 0 0</pose><mass>1</mass><inertia><ixx>1e-3</ixx>"
        "<iyy>1e-2</iyy><izz>1e-2</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
    )
    (tmp_path / "arm.sdf").write_text(
        textwrap.dedent(f"""\
        <?xml version="1.0"?>
        <sdf version="1.9">
          <model name="meshy">
            <link name="a">{inertial.format(x=0.15)}</link>
            <link name="b"><pose>0.3 0 0 0 0 0</pose>{inertial.format(x=0.2)}
              <visual name="b_bar"><geometry><mesh><uri>bar.obj</uri></mesh></geometry></visual>
            </link>
            <joint name="j1" type="revolute"><parent>world</parent><child>a</child>
              <axis><xyz>0 -1 0</xyz></axis></joint>
            <joint name="j2" type="revolute"><parent>a</parent><child>b</child>
              <axis><xyz>0 -1 0</xyz></axis></joint>
          </model>
        </sdf>
        """)
    )
    arm = load_arm_model(tmp_path / "arm.sdf", stiffness=[500.0, 400.0], motor_inertia=[0.1, 0.1])
    assert arm.params.l2 == pytest.approx(0.4)  # the mesh's reach
    commands = meshcat_commands(animation_html(*_motion([0.5, 0.5], n=9), arm.params, arm=arm))
    assert b"/drake/visualizer/meshy/b/meshy/b_bar" in commands
    assert b"# fjr_drake animation test: link b's bar" in commands  # the .obj itself


def test_the_drawing_follows_the_angle_map(acrobot):
    """The file's joints and tip, posed through the angle map, lie on the motor-angle arm
    (same q) in the arm's plane."""
    from pydrake.geometry import Meshcat, MeshcatParams

    arm = load_arm_model(
        ACROBOT, stiffness=[1400.0, 2000.0], motor_inertia=[0.3, 0.1], tip_frame="hand"
    )
    scene = build_file_scene(arm, arm.params, Meshcat(MeshcatParams(host="localhost")))
    plant = scene.plant
    context = plant.CreateDefaultContext()
    motor = scene.instances["motor"]
    axis = -arm.X_WP.rotation().col(1)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 2)
        scene.set_angles(context, "arm", q)
        scene.set_angles(context, "motor", q)
        pairs = [
            (plant.GetJointByName("elbow").frame_on_parent(), plant.GetFrameByName("elbow", motor)),
            (plant.GetFrameByName("hand"), plant.GetBodyByName("link2", motor).body_frame()),
        ]
        for k, (file_frame, twin_frame) in enumerate(pairs):
            p_file = file_frame.CalcPoseInWorld(context).translation()
            p_twin = twin_frame.CalcPoseInWorld(context).translation()
            if k == 1:  # the twin's tip: l2 along its link 2
                p_twin = twin_frame.CalcPoseInWorld(context) @ np.array([arm.params.l2, 0, 0])
            d = p_file - p_twin
            np.testing.assert_allclose(d - (d @ axis) * axis, 0.0, atol=1e-12)


@pytest.mark.browser
def test_the_file_animation_renders_in_chromium(acrobot, tmp_path):
    from PIL import Image
    from test_animation import _pixels_of, screenshot  # the sibling test module

    html = tmp_path / "acrobot.html"
    # final pose: link 1 horizontal to the right, link 2 straight up
    html.write_text(animation_html(*_motion([0.0, np.pi / 2]), acrobot.params, arm=acrobot))
    png = tmp_path / "shot.png"
    screenshot(html, png, tmp_path / "profile", virtual_ms=5_000)
    image = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    red, blue = _pixels_of(image, RED), _pixels_of(image, BLUE)
    assert len(red) > 40 and len(blue) > 40
    shoulder = np.array([300.0, 400.0])  # (row, column): the view is centred on joint 1
    (r1, c1), (r2, c2) = red.mean(axis=0), blue.mean(axis=0)
    assert c1 > shoulder[1] + 20 and abs(r1 - shoulder[0]) < 15  # link 1 to the right
    assert r2 < shoulder[0] - 40 and c2 > c1  # link 2 up from the elbow
