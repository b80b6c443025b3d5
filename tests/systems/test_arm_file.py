"""`load_arm_model`: ArmParams from a URDF/SDFormat file, checked against the file's plant."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydrake.common import FindResourceOrThrow
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from fjr_drake.errors import ModelFileError
from fjr_drake.model import dynamics as dyn
from fjr_drake.scenario.arm import ArmSpec
from fjr_drake.systems.arm_file import arm_from_spec, cross_check, load_arm_model

ROOT = Path(__file__).resolve().parents[2]
ACROBOT = "package://drake/examples/acrobot/Acrobot.urdf"
STIFFNESS, MOTOR_INERTIA = [1400.0, 2000.0], [0.3, 0.1]


@pytest.fixture(scope="module")
def acrobot():
    return load_arm_model(ACROBOT, stiffness=STIFFNESS, motor_inertia=MOTOR_INERTIA)


def test_acrobot_parameters(acrobot):
    p = acrobot.params
    # Acrobot.urdf: links of 1 kg, joint to joint 1 m, centres of mass at 0.5 m and 1 m,
    # iyy (the joint axis is y) 0.083 and 0.33, joint damping 0.1; Drake's gravity
    expected = dict(m1=1.0, m2=1.0, l1=1.0, lc1=0.5, lc2=1.0, I1=0.083, I2=0.33)
    expected.update(b1=0.1, b2=0.1, g=9.81, k1=1400.0, k2=2000.0, J1=0.3, J2=0.1)
    for name, value in expected.items():
        assert getattr(p, name) == pytest.approx(value, rel=1e-12, abs=1e-15), name
    # link 2's visual cylinder (length 2.1, centred 1 m below the elbow) ends 2.05 m out
    assert p.l2 == pytest.approx(2.05, rel=1e-12)
    assert acrobot.joint_names == ("shoulder", "elbow")
    assert acrobot.actuated == (False, True)  # the file's transmission drives the elbow only
    # the file's zero pose hangs straight down: q1 = -pi/2, q2 = 0 in the package's angles
    np.testing.assert_allclose(acrobot.offset, [math.pi / 2, 0.0], atol=1e-15)
    np.testing.assert_array_equal(acrobot.sign, [1.0, 1.0])
    np.testing.assert_allclose(acrobot.from_file_angles([0.0, 0.0]), [-math.pi / 2, 0.0])
    q = np.array([0.3, -1.2])
    np.testing.assert_allclose(acrobot.from_file_angles(acrobot.to_file_angles(q)), q)


def test_acrobot_tip_frame():
    arm = load_arm_model(
        ACROBOT, stiffness=STIFFNESS, motor_inertia=MOTOR_INERTIA, tip_frame="hand"
    )
    assert arm.params.l2 == pytest.approx(2.1, rel=1e-12)
    assert "hand" in arm.sources["l2"]


def test_acrobot_matches_its_plant(acrobot):
    errors = cross_check(acrobot, samples=200, seed=1)
    assert max(errors.values()) < 1e-12, errors


def test_acrobot_at_rest_hangs_with_zero_gravity_torque(acrobot):
    # the file's zero pose: hanging straight down, no gravity torque in either model
    q = acrobot.from_file_angles([0.0, 0.0])
    np.testing.assert_allclose(dyn.gravity(q, acrobot.params), [0.0, 0.0], atol=1e-14)
    _, _, grav = acrobot.plant_terms(q, [0.0, 0.0])
    np.testing.assert_allclose(grav, [0.0, 0.0], atol=1e-14)


def test_the_resource_lookup_and_a_plain_path_agree(acrobot):
    path = FindResourceOrThrow("drake/examples/acrobot/Acrobot.urdf")
    arm = load_arm_model(path, stiffness=STIFFNESS, motor_inertia=MOTOR_INERTIA)
    assert arm.params == acrobot.params
    assert arm.path == acrobot.path


def test_rotor_inertia_in_the_mass_matrix_is_left_to_the_motors(tmp_path):
    # Drake adds the reflected rotor inertia to M; the cross-check takes it out
    arm = load_arm_model(_sdf(tmp_path), stiffness=[300.0, 200.0], motor_inertia=[None, 0.05])
    context = arm.plant.CreateDefaultContext()
    q, dq = np.array([0.2, 0.4]), np.zeros(2)
    with_rotor = arm.plant_terms(q, dq, context)[0]
    without = arm.plant_terms(q, dq)[0]
    assert with_rotor[0, 0] - without[0, 0] == pytest.approx(SDF["J1"], rel=1e-12)


# -- a second arm, written by the test: SDFormat, turned in the world, antiparallel axes,
# a welded body on link 1, full inertia tensors, a mesh for link 2, drake: actuator tags

SDF = dict(
    axis=np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0]),
    origin=np.array([0.3, -0.2, 0.5]),
    phi1=math.radians(70.0),  # link 1's angle (package convention) at the file's zero pose
    phi2=math.radians(-50.0),  # link 2's, relative to link 1
    l1=0.55,
    l2=0.45,
    lc1_body=0.2,
    m1_body=2.5,
    m_housing=0.5,  # welded to link 1 at the elbow
    lc2=0.18,
    m2=1.2,
    rotor=2e-4,
    gear=40.0,
    damping2=0.2,
)
SDF["J1"] = SDF["rotor"] * SDF["gear"] ** 2


def _rpy(R) -> str:
    return " ".join(f"{v:.17g}" for v in RollPitchYaw(RotationMatrix(R)).vector())


def _pose(X: RigidTransform) -> str:
    return " ".join(f"{v:.17g}" for v in X.translation()) + " " + _rpy(X.rotation().matrix())


def _box_inertia(mass, size):
    x, y, z = size
    return mass / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])


def _turn(axis, angle):
    from pydrake.common.eigen_geometry import AngleAxis

    return RotationMatrix(AngleAxis(angle, np.asarray(axis, float))).matrix()


def _sdf(tmp_path, *, com_off_line=0.0) -> str:
    """Write the second arm (and its mesh) into tmp_path; returns the .sdf path."""
    s = SDF
    a = s["axis"]
    up = np.array([0.0, 0.0, 1.0])
    horizontal = np.cross(up, a)
    u1 = math.cos(s["phi1"]) * horizontal + math.sin(s["phi1"]) * up
    u2 = _turn(a, s["phi2"]) @ u1
    o1 = s["origin"]
    o2 = o1 + s["l1"] * u1 + 0.03 * a  # an offset along the axis does not matter
    R_W1 = RollPitchYaw(0.3, -0.2, 0.9).ToRotationMatrix().matrix()  # arbitrary link frames
    R_W2 = RollPitchYaw(-0.7, 0.4, 2.1).ToRotationMatrix().matrix()
    R_WI1 = RollPitchYaw(0.1, 0.5, -0.3).ToRotationMatrix().matrix()  # principal axes
    R_WI2 = RollPitchYaw(-0.4, 0.2, 0.8).ToRotationMatrix().matrix()
    com1 = o1 + s["lc1_body"] * u1 - 0.015 * a + com_off_line * np.cross(a, u1)
    com2 = o2 + s["lc2"] * u2 + 0.01 * a
    inertia1 = _box_inertia(s["m1_body"], (0.6, 0.05, 0.07))
    inertia2 = _box_inertia(s["m2"], (0.5, 0.04, 0.04))

    def inertial(mass, com, R_WI, diag, R_WL, o):
        X = RigidTransform(RotationMatrix(R_WL.T @ R_WI), R_WL.T @ (com - o))
        ixx, iyy, izz = diag
        return (
            f"<inertial><pose>{_pose(X)}</pose><mass>{mass}</mass><inertia>"
            f"<ixx>{ixx:.17g}</ixx><iyy>{iyy:.17g}</iyy><izz>{izz:.17g}</izz>"
            "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
        )

    # link 2's mesh: a bar along x from -0.02 to l2 (its reach), in a frame V with x = u2
    R_WV = np.column_stack([u2, np.cross(a, u2), a])
    lo, hi, w = -0.02, s["l2"], 0.02
    corners = [(x, y, z) for x in (lo, hi) for y in (-w, w) for z in (-w, w)]
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    (tmp_path / "link2_bar.obj").write_text(
        "# fjr_drake test mesh: link 2's bar\n"
        + "".join(f"v {x} {y} {z}\n" for x, y, z in corners)
        + "".join(f"f {a_} {b} {c} {d}\n" for a_, b, c, d in faces)
    )
    X_2V = RigidTransform(RotationMatrix(R_W2.T @ R_WV), np.zeros(3))
    R_W1box = np.column_stack([u1, np.cross(a, u1), a])
    X_1box = RigidTransform(RotationMatrix(R_W1.T @ R_W1box), R_W1.T @ (0.5 * s["l1"] * u1))
    housing_com = o2 - 0.03 * a
    text = f"""\
        <?xml version="1.0"?>
        <sdf xmlns:drake="http://drake.mit.edu" version="1.9">
          <model name="second_arm">
            <link name="base"><pose>{_pose(RigidTransform(o1))}</pose>
              <visual name="base_block"><geometry><box><size>0.1 0.1 0.1</size></box></geometry>
              </visual>
            </link>
            <joint name="weld" type="fixed"><parent>world</parent><child>base</child></joint>
            <link name="upper">
              <pose>{_pose(RigidTransform(RotationMatrix(R_W1), o1))}</pose>
              {inertial(s["m1_body"], com1, R_WI1, inertia1, R_W1, o1)}
              <visual name="upper_bar"><pose>{_pose(X_1box)}</pose>
                <geometry><box><size>{s["l1"]} 0.05 0.05</size></box></geometry></visual>
            </link>
            <link name="housing">
              <pose>{_pose(RigidTransform(housing_com))}</pose>
              <inertial><mass>{s["m_housing"]}</mass><inertia><ixx>1e-3</ixx><iyy>2e-3</iyy>
                <izz>3e-3</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>
            </link>
            <joint name="housing_weld" type="fixed"><parent>upper</parent><child>housing</child>
            </joint>
            <link name="lower">
              <pose>{_pose(RigidTransform(RotationMatrix(R_W2), o2))}</pose>
              {inertial(s["m2"], com2, R_WI2, inertia2, R_W2, o2)}
              <visual name="lower_mesh"><pose>{_pose(X_2V)}</pose>
                <geometry><mesh><uri>link2_bar.obj</uri></mesh></geometry></visual>
            </link>
            <joint name="shoulder_pitch" type="revolute"><parent>base</parent><child>upper</child>
              <axis><xyz>{" ".join(f"{v:.17g}" for v in R_W1.T @ a)}</xyz></axis>
              <drake:rotor_inertia>{s["rotor"]}</drake:rotor_inertia>
              <drake:gear_ratio>{s["gear"]}</drake:gear_ratio>
            </joint>
            <joint name="elbow_pitch" type="revolute"><parent>upper</parent><child>lower</child>
              <axis><xyz>{" ".join(f"{v:.17g}" for v in R_W2.T @ -a)}</xyz>
                <dynamics><damping>{s["damping2"]}</damping></dynamics></axis>
            </joint>
          </model>
        </sdf>
        """
    path = tmp_path / "second_arm.sdf"
    path.write_text(textwrap.dedent(text))
    return str(path)


@pytest.fixture(scope="module")
def second_arm(tmp_path_factory):
    path = _sdf(tmp_path_factory.mktemp("second"))
    return load_arm_model(path, stiffness=[300.0, 200.0], motor_inertia=[None, 0.05])


def test_second_arm_parameters(second_arm):
    s, p = SDF, second_arm.params
    m1 = s["m1_body"] + s["m_housing"]
    lc1 = (s["m1_body"] * s["lc1_body"] + s["m_housing"] * s["l1"]) / m1
    assert p.m1 == pytest.approx(m1, rel=1e-12)
    assert p.lc1 == pytest.approx(lc1, rel=1e-12)
    assert (p.l1, p.l2, p.lc2, p.m2) == pytest.approx(
        (s["l1"], s["l2"], s["lc2"], s["m2"]), rel=1e-12
    )
    assert p.J1 == pytest.approx(s["J1"], rel=1e-12)  # from the drake: tags
    assert (p.J2, p.b1, p.b2) == pytest.approx((0.05, 0.0, s["damping2"]), rel=1e-12)
    assert second_arm.link_bodies[0] == ("upper", "housing")
    assert second_arm.sources["J1"].startswith("file") and second_arm.sources["J2"] == "argument"
    assert "visual" in second_arm.sources["l2"]
    # the axes are antiparallel: joint 2 turns the other way; the zero pose is bent
    np.testing.assert_array_equal(second_arm.sign, [1.0, -1.0])
    np.testing.assert_allclose(second_arm.offset, [-s["phi1"], s["phi2"]], atol=1e-12)
    np.testing.assert_allclose(second_arm.from_file_angles([0, 0]), [s["phi1"], s["phi2"]])


def test_second_arm_matches_its_plant(second_arm):
    errors = cross_check(second_arm, samples=200, seed=3)
    assert max(errors.values()) < 1e-12, errors


# -- files that are refused

_URDF_LINK = """
  <link name="{name}">
    <inertial><origin xyz="0 0 -0.25"/><mass value="1"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.001"/></inertial>
  </link>"""


def _urdf(tmp_path, joints: str, links=("a", "b", "c"), weld=True) -> str:
    body = "".join(_URDF_LINK.format(name=n) for n in links)
    base = '<joint name="weld" type="fixed"><parent link="world"/><child link="a"/></joint>'
    path = tmp_path / "arm.urdf"
    path.write_text(f'<robot name="r">{body}{base if weld else ""}{joints}</robot>')
    return str(path)


def _joint(name, kind, parent, child, axis="0 1 0", xyz="0 0 -0.5"):
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}"/><axis xyz="{axis}"/></joint>'
    )


TWO = _joint("j1", "revolute", "a", "b", xyz="0 0 0") + _joint("j2", "revolute", "b", "c")


def _load(path, **kwargs):
    options = dict(stiffness=[100.0, 100.0], motor_inertia=[0.01, 0.01], l2=0.5)
    return load_arm_model(path, **{**options, **kwargs})


def test_a_plain_two_joint_urdf_loads(tmp_path):
    arm = _load(_urdf(tmp_path, TWO))
    assert arm.params.l1 == pytest.approx(0.5) and arm.params.lc2 == pytest.approx(0.25)
    assert max(cross_check(arm, samples=50).values()) < 1e-12


@pytest.mark.parametrize(
    ("joints", "links", "weld", "message"),
    [
        (
            TWO + _joint("j3", "revolute", "c", "d"),
            ("a", "b", "c", "d"),
            True,
            r"3 revolute joint\(s\) \('j1', 'j2', 'j3'\); the arm needs exactly two, in series",
        ),
        (
            _joint("j1", "revolute", "a", "b", xyz="0 0 0"),
            ("a", "b"),
            True,
            r"1 revolute joint\(s\) \('j1'\); the arm needs exactly two",
        ),
        (
            _joint("j1", "revolute", "a", "b", xyz="0 0 0")
            + _joint("j2", "revolute", "b", "c", axis="1 0 0"),
            ("a", "b", "c"),
            True,
            r"the joint axes are not parallel: 'j1' turns about \[0\.0, 1\.0, 0\.0\] and 'j2' "
            r"about \[1\.0, 0\.0, 0\.0\] \(world frame, file's zero pose\), 90 degrees apart; "
            r"the planar arm needs parallel axes",
        ),
        (
            TWO,
            ("a", "b", "c"),
            False,
            r"a floating base: body 'a' is not attached to the world, so Drake gives it a "
            r"6-dof floating joint; the arm needs a fixed base: weld it to the world",
        ),
        (
            _joint("j1", "prismatic", "a", "b", xyz="0 0 0") + _joint("j2", "revolute", "b", "c"),
            ("a", "b", "c"),
            True,
            r"joint 'j1' is a prismatic joint; the arm needs exactly two revolute",
        ),
        (
            _joint("j1", "revolute", "a", "b", xyz="0 0 0") + _joint("j2", "revolute", "a", "c"),
            ("a", "b", "c"),
            True,
            r"joints 'j1' and 'j2' both hang from the base; the arm needs a serial chain",
        ),
    ],
    ids=["three_joints", "one_joint", "non_parallel_axes", "floating_base", "prismatic", "tree"],
)
def test_refused_files(tmp_path, joints, links, weld, message):
    with pytest.raises(ModelFileError, match=message):
        _load(_urdf(tmp_path, joints, links, weld))


def test_refused_com_off_the_line(tmp_path):
    path = _sdf(tmp_path, com_off_line=0.01)
    with pytest.raises(
        ModelFileError,
        match=r"the centre of mass of link 1 is 0\.00833333 m off the line from joint "
        r"'shoulder_pitch' to 'elbow_pitch' \(0\.0152 of the link's 0\.55 m\); the planar "
        r"model puts it on that line",
    ):
        load_arm_model(path, stiffness=[300.0, 200.0], motor_inertia=[None, 0.05])


def test_refused_gravity_out_of_the_plane():
    with pytest.raises(
        ModelFileError,
        match=r"gravity \[0\.0, 1\.0, -9\.81\] m/s\^2 is not in the arm's plane: 5\.82 degrees "
        r"out of the plane normal to the joint axis \[0\.0, 1\.0, 0\.0\]",
    ):
        load_arm_model(
            ACROBOT, stiffness=STIFFNESS, motor_inertia=MOTOR_INERTIA, gravity=[0, 1, -9.81]
        )


def test_refused_missing_values(tmp_path):
    with pytest.raises(
        ModelFileError,
        match=r"joint 'shoulder' has no drake:rotor_inertia \(no actuator at all\); give "
        r"arm\.motor_inertia\[0\]",
    ):
        load_arm_model(ACROBOT, stiffness=STIFFNESS)
    with pytest.raises(ModelFileError, match="link 2 has no geometry to measure its length"):
        _load(_urdf(tmp_path, TWO), l2=None)
    with pytest.raises(ModelFileError, match=r"tip_frame 'hand' is on body 'upper_link', not"):
        _load_acrobot_with_frame(tmp_path)
    with pytest.raises(ModelFileError, match=r"reflected motor inertia of 0\.32 kg m\^2"):
        load_arm_model(_sdf(tmp_path), stiffness=[300.0, 200.0], motor_inertia=[0.3, 0.05])
    with pytest.raises(ModelFileError, match="model file not found"):
        load_arm_model(tmp_path / "nothing.urdf", stiffness=STIFFNESS)
    with pytest.raises(ModelFileError, match="Drake's parser refused the file"):
        (tmp_path / "bad.urdf").write_text("<robot name='r'><link name='a'></robot>")
        load_arm_model(tmp_path / "bad.urdf", stiffness=STIFFNESS)


def _load_acrobot_with_frame(tmp_path):
    text = Path(FindResourceOrThrow("drake/examples/acrobot/Acrobot.urdf")).read_text()
    text = text.replace(
        '<frame name="hand" link="lower_link"', '<frame name="hand" link="upper_link"'
    )
    (tmp_path / "acrobot.urdf").write_text(text)
    return load_arm_model(
        tmp_path / "acrobot.urdf",
        stiffness=STIFFNESS,
        motor_inertia=MOTOR_INERTIA,
        tip_frame="hand",
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(stiffness=[1.0]), r"stiffness must be two numbers"),
        (dict(stiffness=[1.0, -2.0]), r"stiffness\[1\] must be finite and > 0"),
        (dict(stiffness=STIFFNESS, motor_inertia=[0.1, "x"]), r"motor_inertia\[1\] must be a"),
        (dict(stiffness=STIFFNESS, damping=[-0.1, 0.0]), r"damping\[0\] must be finite and >= 0"),
        (dict(stiffness=STIFFNESS, l2=1.0, tip_frame="hand"), "either arm.l2 or arm.tip_frame"),
        (dict(stiffness=STIFFNESS, l2=-1.0), r"l2 must be finite and > 0 \(m\)"),
        (dict(stiffness=STIFFNESS, gravity=[0.0, -9.81]), "gravity must be a finite 3-vector"),
    ],
)
def test_arguments_are_validated(kwargs, message):
    with pytest.raises(ValueError, match=message):
        load_arm_model(ACROBOT, **kwargs)


def test_arm_from_spec(acrobot):
    spec = ArmSpec(model=ACROBOT, stiffness=STIFFNESS, motor_inertia=MOTOR_INERTIA)
    params, arm = arm_from_spec(spec)
    assert params == acrobot.params and arm.joint_names == acrobot.joint_names
    params, arm = arm_from_spec(ArmSpec())
    assert arm is None and params.m1 == 6.0


def test_the_acrobot_scenario_example_loads():
    data = yaml.safe_load((ROOT / "scenarios" / "acrobot_flexible.yaml").read_text())
    params, arm = arm_from_spec(ArmSpec.from_mapping(data["arm"]))
    assert (params.k1, params.k2, params.J1, params.J2) == (1400.0, 2000.0, 0.3, 0.1)
    assert params.l2 == pytest.approx(2.1, rel=1e-12)  # the "hand" frame
    assert max(cross_check(arm, samples=50).values()) < 1e-12


def _double_pendulum(tmp_path) -> Path:
    """example-robot-data's double_pendulum_continuous.urdf (a SolidWorks export) as a
    user brings it: the base welded to the world, the meshes (package://example-robot-data
    URIs) stripped. Skipped when the package is not installed (the `test` extra has it)."""
    import importlib.metadata
    import re

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (pip install example-robot-data)")
    source = Path(dist.locate_file(
        "cmeel.prefix/share/example-robot-data/robots/double_pendulum_description/urdf/"
        "double_pendulum_continuous.urdf"
    ))  # fmt: skip
    if not source.is_file():
        pytest.skip(f"example-robot-data has no {source.name} here")
    text = source.read_text()
    text = re.sub(r"<visual>.*?</visual>|<collision>.*?</collision>", "", text, flags=re.S)
    text = text.replace(
        '<link\n    name="base_link">',
        '<link name="world"/><joint name="weld" type="fixed"><parent link="world"/>'
        '<child link="base_link"/></joint>\n  <link\n    name="base_link">',
    )
    path = tmp_path / "double_pendulum.urdf"
    path.write_text(text)
    return path


def test_a_cad_export_loads_with_the_default_tolerance(tmp_path):
    """Its link 1's centre of mass is 2.17 um off the line of a 0.1 m link (2.2e-5 of its
    length): the default tolerance takes its projection, records what it left out, and the
    model stays within the cross-check's limit of the file's plant."""
    path = _double_pendulum(tmp_path)
    arm = load_arm_model(path, stiffness=[20.0, 10.0], motor_inertia=[1e-3, 3e-4], l2=0.2)
    assert arm.params.l1 == pytest.approx(0.1) and arm.params.m2 == pytest.approx(0.33238)
    assert arm.dropped["com1_off_line_m"] == pytest.approx(2.1727e-6, rel=1e-4)
    assert arm.dropped["com1_off_line"] == pytest.approx(2.1727e-5, rel=1e-4)
    assert max(arm.dropped[f"model_error_{n}"] for n in ("M", "Cdq", "G")) < 1e-4
    assert "centre of mass 1 2.17e-06 m off its line" in arm.describe()
    # the tolerance it needs: a tighter one is refused with the key and the value to give
    with pytest.raises(
        ModelFileError,
        match=r"within arm\.tolerance = 1e-06 of the length; raise arm\.tolerance to 5e-05",
    ):
        load_arm_model(
            path, stiffness=[20.0, 10.0], motor_inertia=[1e-3, 3e-4], l2=0.2, tolerance=1e-6
        )
    # without geometry (the meshes were stripped) link 2's length is asked for by its key
    with pytest.raises(ModelFileError, match=r"give arm\.l2 \(m, joint 2 to the tip\) or arm\.tip"):
        load_arm_model(path, stiffness=[20.0, 10.0], motor_inertia=[1e-3, 3e-4])


def test_what_the_planar_model_left_out_is_recorded(tmp_path, monkeypatch):
    """resolve_scenario records it (fjr paper writes it to arm.json, every command prints it)."""
    from fjr_drake.scenario.scenario import load_scenario
    from fjr_drake.sim.arm import arm_summary, resolve_scenario

    monkeypatch.setenv("FJR_CACHE_DIR", str(tmp_path / "cache"))
    path = _double_pendulum(tmp_path)
    arm = {"model": str(path), "stiffness": [20.0, 10.0], "motor_inertia": [1e-3, 3e-4]}
    data = {"arm": {**arm, "l2": 0.2}, "disturbance": {"amplitude": 2.8}}
    (tmp_path / "dp.yaml").write_text(yaml.safe_dump(data))
    record: dict = {}
    resolve_scenario(load_scenario(tmp_path / "dp.yaml"), record=record)
    dropped = record["arm_file"]["dropped"]
    assert dropped["com1_off_line_m"] == pytest.approx(2.1727e-6, rel=1e-4)
    assert "left out by the planar model: centre of mass 1 2.17e-06 m" in arm_summary(record)
