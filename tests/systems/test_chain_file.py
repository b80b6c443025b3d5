"""Arms of n joints from model files (`systems.chain_file`): the joints chosen, the rest
welded, the extraction checked against the file's own MultibodyPlant, and one-line
refusals for what cannot be handled."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.errors import ModelFileError
from fjr_drake.model import rigid_body as rb
from fjr_drake.systems.chain_file import design_range, installed_packages, load_chain_model

PANDA = "package://example-robot-data/robots/panda_description/urdf/panda.urdf"
KINOVA = "package://example-robot-data/robots/kinova_description/robots/kinova.urdf"
needs_robots = pytest.mark.skipif(
    "example-robot-data" not in installed_packages(),
    reason="needs example-robot-data (pip install example-robot-data, in the test extra)",
)

#: A 3-joint SDFormat arm written here, with a prismatic slide between joints 2 and 3 and a
#: floating base: what a real file carries beside its revolute joints.
SDF = """<?xml version="1.0"?>
<sdf version="1.7">
  <model name="arm">
    <link name="base"><inertial><mass>5</mass></inertial></link>
    {links}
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


def _link(name, mass, pose):
    return (
        f'<link name="{name}"><pose>{pose}</pose><inertial><mass>{mass}</mass><inertia>'
        "<ixx>0.02</ixx><iyy>0.03</iyy><izz>0.015</izz><ixy>0.001</ixy><ixz>0</ixz><iyz>0</iyz>"
        "</inertia><pose>0.1 0.02 0.05 0 0 0</pose></inertial></link>"
    )


@pytest.fixture(scope="module")
def sdf_arm(tmp_path_factory):
    links = "".join(
        _link(n, m, p)
        for n, m, p in (
            ("l1", 3.0, "0 0 0 0 0 0"),
            ("l2", 2.0, "0 0 0.3 0 0 0"),
            ("l3", 0.5, "0 0 0.3 0 0 0"),
            ("l4", 1.0, "0.4 0 0.3 0 0 0"),
        )
    )
    path = tmp_path_factory.mktemp("arm") / "arm.sdf"
    path.write_text(SDF.format(links=links))
    return path


@needs_robots
def test_the_panda_loads_with_its_fingers_welded_and_its_base_fixed(caplog):
    with caplog.at_level("WARNING", logger="drake"):
        arm = load_chain_model(PANDA, stiffness=1e4, motor_inertia=[0.2] * 4 + [0.05] * 3)
    # the file's <safety_controller> tags (Drake reads past them) are listed, not printed
    assert not [r for r in caplog.records if "safety_controller" in r.getMessage()]
    assert arm.ignored.get("<safety_controller> of <joint>", 0) >= 7
    assert any("safety_controller" in line for line in arm.dropped())
    assert arm.joint_names == tuple(f"panda_joint{k}" for k in range(1, 8))
    assert set(arm.welded) == {"panda_finger_joint1", "panda_finger_joint2"}
    assert arm.base_welded and arm.base == "panda_link0"
    # the extraction reproduces the file's plant (checked at load, to 1e-9)
    assert max(arm.cross_check.values()) < 1e-12
    # the hand and the fingers (welded) count in the last link's mass
    assert arm.params.mass[6] > 1.0
    np.testing.assert_allclose(arm.params.motor_inertia, [0.2] * 4 + [0.05] * 3)
    assert arm.limits.shape == (7, 2) and np.all(arm.limits[:, 0] < arm.limits[:, 1])


@needs_robots
def test_the_chain_to_a_tip_frame_is_the_same_arm():
    by_tip = load_chain_model(PANDA, stiffness=1e4, motor_inertia=0.1, tip_frame="panda_link7")
    by_name = load_chain_model(
        PANDA, stiffness=1e4, motor_inertia=0.1, joints=[f"panda_joint{k}" for k in range(1, 8)]
    )
    assert by_tip.joint_names == by_name.joint_names
    q = np.linspace(-1.0, 1.0, 7)
    np.testing.assert_allclose(
        rb.mass_matrix(q, by_tip.params).astype(float),
        rb.mass_matrix(q, by_name.params).astype(float),
        rtol=1e-13,
    )


def test_a_slide_on_the_arm_is_welded_where_it_is_told(sdf_arm):
    """The prismatic slide between j2 and j3 welded at 0.05 m: link 2 carries the slide's
    body there, and the extraction matches the file's plant (the slide held)."""
    arm = load_chain_model(
        sdf_arm, stiffness=[900.0, 800.0, 700.0], motor_inertia=0.05, joints=["j1", "j2", "j3"],
        weld={"slide": 0.05},
    )  # fmt: skip
    assert arm.welded == {"slide": 0.05} and arm.base_welded
    assert max(arm.cross_check.values()) < 1e-12
    np.testing.assert_allclose(arm.params.mass, [3.0, 2.5, 1.0])
    other = load_chain_model(
        sdf_arm, stiffness=800.0, motor_inertia=0.05, joints=["j1", "j2", "j3"]
    )
    assert not np.allclose(other.params.com[1], arm.params.com[1])  # the slide moved


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"joints": ["j1", "nope"]}, r"arm\.joints names 'nope', which is not a movable joint"),
        ({"joints": ["j2", "j1"]}, r"arm\.joints must be joints of one serial chain"),
        ({"joints": ["j1", "slide", "j3"]}, r"'slide' on the arm's chain is a prismatic joint"),
        ({"weld": {"j9": 0.0}}, r"arm\.weld names \['j9'\]"),
        ({"tip_frame": "hand"}, r"arm\.tip_frame: the file has no frame 'hand'"),
        ({"stiffness": [1.0, 2.0]}, r"arm\.stiffness has 2 entries but the arm has 3 joints"),
        ({"motor_inertia": None}, r"has no drake:rotor_inertia; give arm\.motor_inertia"),
    ],
)
def test_what_cannot_be_handled_is_refused_in_one_line(sdf_arm, options, message):
    kwargs = {"stiffness": 800.0, "motor_inertia": 0.05, "joints": ["j1", "j2", "j3"], **options}
    if "tip_frame" in options:
        kwargs.pop("joints")
    with pytest.raises(ModelFileError, match=message) as info:
        load_chain_model(sdf_arm, **kwargs)
    assert "\n" not in str(info.value)


def test_a_missing_file_names_the_key(tmp_path):
    with pytest.raises(ModelFileError, match=r"model file not found: .*\(arm\.model\)"):
        load_chain_model(tmp_path / "none.urdf", stiffness=1.0, motor_inertia=1.0)


@pytest.mark.parametrize(
    ("lower", "upper", "expected"),
    [
        (0.82, 5.46, [0.82, 5.46]),  # a Kinova joint: past pi, less than a turn, kept whole
        (-2.9, 2.9, [-2.9, 2.9]),
        (-2 * np.pi, 2 * np.pi, [-np.pi, np.pi]),  # two turns: every angle once
        (-np.inf, np.inf, [-np.pi, np.pi]),  # a continuous joint
    ],
)
def test_the_design_range_is_the_files_limits_within_a_turn(lower, upper, expected):
    np.testing.assert_allclose(design_range(lower, upper), expected)


@needs_robots
def test_limits_past_pi_and_drakes_ignored_values_on_the_kinova(caplog):
    """kinova.urdf: a free base, continuous joints, limits past pi and transmissions whose
    gear ratios (and those on fixed finger joints) Drake reads past: listed, not printed."""
    with caplog.at_level("WARNING", logger="drake"):
        arm = load_chain_model(
            KINOVA, stiffness=5000.0, motor_inertia=0.07, tip_frame="j2s6s200_end_effector"
        )
    assert not [r for r in caplog.records if "mechanicalReduction" in r.getMessage()]
    assert arm.ignored["<mechanicalReduction> of <actuator>"] == 6
    assert arm.ignored["<transmission> of a fixed joint"] == 4
    assert arm.n == 6 and arm.base_welded
    np.testing.assert_allclose(arm.limits[1], [0.820304748437, 5.46288055874])
    np.testing.assert_allclose(arm.limits[0], [-np.pi, np.pi])  # continuous
