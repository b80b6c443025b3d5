"""Arms at other scales than the paper's (issue 18): a 0.5 kg desktop arm (URDF, motors in
drake:rotor_inertia) and a 50 kg arm (SDFormat), each with the paper's scenario sized for
it as a user would (the pulse scaled by the arm's largest gravity torque). Every
controller runs; the paper's law and the improved law meet the paper's targets, the
torque limit scaled to the arm (`design.tuning.torque_scale`)."""

from __future__ import annotations

import textwrap
from dataclasses import replace

import pytest
import yaml

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.design.tuning import torque_scale
from fjr_drake.scenario.scenario import PAPER_CASES, load_scenario
from fjr_drake.sim.arm import resolve_scenario
from fjr_drake.sim.simulate import simulate
from fjr_drake.systems.arm_file import arm_from_spec

#: A desktop arm: 0.3 kg and 0.2 kg rods of 0.15 m and 0.12 m, 1e-7 kg m^2 rotors behind
#: 100:1 gears (J = 1e-3 kg m^2), springs that deflect as much as the paper arm's under
#: gravity (36 and 24 N m/rad).
DESKTOP_URDF = """\
    <?xml version="1.0"?>
    <robot name="desktop" xmlns:drake="http://drake.mit.edu">
      <link name="world"/>
      <link name="base"/>
      <joint name="weld" type="fixed"><parent link="world"/><child link="base"/></joint>
      <link name="link1">
        <inertial><origin xyz="0.075 0 0"/><mass value="0.3"/>
          <inertia ixx="5e-5" iyy="5.625e-4" izz="5.625e-4" ixy="0" ixz="0" iyz="0"/></inertial>
      </link>
      <link name="link2">
        <inertial><origin xyz="0.06 0 0"/><mass value="0.2"/>
          <inertia ixx="2e-5" iyy="2.4e-4" izz="2.4e-4" ixy="0" ixz="0" iyz="0"/></inertial>
      </link>
      <link name="tip"/>
      <joint name="shoulder" type="continuous"><parent link="base"/><child link="link1"/>
        <axis xyz="0 1 0"/><dynamics damping="0.01"/></joint>
      <joint name="elbow" type="continuous"><parent link="link1"/><child link="link2"/>
        <origin xyz="0.15 0 0"/><axis xyz="0 1 0"/><dynamics damping="0.01"/></joint>
      <joint name="tip_weld" type="fixed"><parent link="link2"/><child link="tip"/>
        <origin xyz="0.12 0 0"/></joint>
      <transmission type="SimpleTransmission" name="t1">
        <actuator name="m1"><drake:rotor_inertia value="1e-7"/>
          <drake:gear_ratio value="100"/></actuator>
        <joint name="shoulder"/><mechanicalReduction>1</mechanicalReduction></transmission>
      <transmission type="SimpleTransmission" name="t2">
        <actuator name="m2"><drake:rotor_inertia value="1e-7"/>
          <drake:gear_ratio value="100"/></actuator>
        <joint name="elbow"/><mechanicalReduction>1</mechanicalReduction></transmission>
    </robot>
    """
#: A 50 kg arm: 30 kg and 20 kg links of 0.7 m and 0.6 m, its springs as stiff relative
#: to its gravity torques as the paper arm's (17000 and 12000 N m/rad), 1.0 and 0.5 kg m^2
#: motors, a tip frame.
HEAVY_SDF = """\
    <?xml version="1.0"?>
    <sdf version="1.7">
      <model name="arm50">
        <link name="base"/>
        <joint name="weld" type="fixed"><parent>world</parent><child>base</child></joint>
        <link name="link1">
          <inertial><pose>0.35 0 0 0 0 0</pose><mass>30</mass>
            <inertia><ixx>0.12</ixx><iyy>1.225</iyy><izz>1.225</izz>
              <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>
        </link>
        <link name="link2">
          <pose>0.7 0 0 0 0 0</pose>
          <inertial><pose>0.3 0 0 0 0 0</pose><mass>20</mass>
            <inertia><ixx>0.06</ixx><iyy>0.6</iyy><izz>0.6</izz>
              <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>
        </link>
        <frame name="tip" attached_to="link2"><pose relative_to="link2">0.6 0 0 0 0 0</pose>
        </frame>
        <joint name="shoulder" type="revolute"><parent>base</parent><child>link1</child>
          <axis><xyz>0 1 0</xyz><dynamics><damping>1.0</damping></dynamics></axis></joint>
        <joint name="elbow" type="revolute"><parent>link1</parent><child>link2</child>
          <axis><xyz>0 1 0</xyz><dynamics><damping>0.5</damping></dynamics></axis></joint>
      </model>
    </sdf>
    """
ARMS = {
    "desktop": ("desktop.urdf", DESKTOP_URDF, {"stiffness": [36.0, 24.0]}, 0.5),
    "heavy": (
        "arm50.sdf",
        HEAVY_SDF,
        {"stiffness": [17000.0, 12000.0], "motor_inertia": [1.0, 0.5]},
        50.0,
    ),
}
CONTROLLERS = ("proposed", "improved", "baseline")


@pytest.fixture(scope="module")
def arms(tmp_path_factory):
    """{name: resolved scenario of the paper's law} for each arm, its pulse sized for it."""
    root = tmp_path_factory.mktemp("arms")
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FJR_CACHE_DIR", str(root / "cache"))
        for name, (file, text, extra, _) in ARMS.items():
            (root / file).write_text(textwrap.dedent(text))
            arm = {"model": str(root / file), "tip_frame": "tip", **extra}
            data = {"name": name, "arm": arm, "engine": "fused", "t_end": 3.0}
            path = root / f"{name}.yaml"
            path.write_text(yaml.safe_dump(data))
            sc = load_scenario(path)
            pulse = 100.0 * torque_scale(arm_from_spec(sc.arm)[0])
            sc = replace(sc, disturbance=replace(sc.disturbance, amplitude=pulse))
            out[name] = {c: resolve_scenario(replace(sc, controller=c)) for c in CONTROLLERS}
        yield out


@pytest.mark.parametrize("name", list(ARMS))
def test_the_arms_have_their_own_scale(arms, name):
    sc = arms[name]["proposed"]
    total = sc.nominal.m1 + sc.nominal.m2
    assert total == pytest.approx(ARMS[name][3])
    assert sc.disturbance.amplitude == pytest.approx(100.0 * torque_scale(sc.nominal))


@pytest.mark.parametrize("name", list(ARMS))
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_controller_runs_and_the_laws_meet_the_targets(arms, name, controller):
    result = simulate(arms[name][controller])
    row = evaluate(result)
    assert result.ok, result.error
    if controller != "baseline":  # the baseline is the comparison, not held to targets
        assert row["targets_met"], row["target_failures"]


@pytest.mark.slow
@pytest.mark.parametrize("name", list(ARMS))
@pytest.mark.parametrize("controller", ["proposed", "improved"])
@pytest.mark.parametrize("case", [c for c in PAPER_CASES if c != "nominal"])
def test_the_laws_meet_the_perturbed_targets(arms, name, controller, case):
    sc = replace(arms[name][controller], name=case, plant=PAPER_CASES[case])
    row = evaluate(simulate(sc))
    assert row["targets_met"], row["target_failures"]
