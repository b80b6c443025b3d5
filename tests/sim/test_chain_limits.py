"""A chain's motion is checked against the file's joint limits before any design: the
design's box is those limits, so a pose outside them is refused in one line."""

from __future__ import annotations

import pytest

from fjr_drake.scenario.scenario import scenario_from_yaml
from fjr_drake.sim.chain_arm import check_limits
from fjr_drake.systems.chain_file import installed_packages, load_chain_model

KINOVA = "package://example-robot-data/robots/kinova_description/robots/kinova.urdf"
needs_robots = pytest.mark.skipif(
    "example-robot-data" not in installed_packages(),
    reason="needs example-robot-data (pip install example-robot-data, in the test extra)",
)
SCENARIO = """
name: kinova
arm: {{model: {model}, tip_frame: j2s6s200_end_effector, stiffness: 5000.0, motor_inertia: 0.07}}
trajectory: {{q0: [0.0, 2.9, 1.3, 0.0, 2.0, 0.0], qf: {qf}, duration: 2.0}}
"""


@pytest.fixture(scope="module")
def kinova():
    return load_chain_model(
        KINOVA, stiffness=5000.0, motor_inertia=0.07, tip_frame="j2s6s200_end_effector"
    )


@needs_robots
def test_a_motion_past_pi_inside_the_limits_is_accepted(kinova):
    # joint 2 from 2.9 to 3.6 rad (its limits 0.82 to 5.46), joint 1 (continuous) to 4 rad
    sc = scenario_from_yaml(SCENARIO.format(model=KINOVA, qf="[4.0, 3.6, 1.8, 0.4, 2.4, 0.5]"))
    check_limits(sc, kinova)


@needs_robots
@pytest.mark.parametrize(
    ("qf", "message"),
    [
        ("[0.6, 3.6, 6.0, 0.4, 2.4, 0.5]", r"qf puts joint 2 \('j2s6s200_joint_3'\) at 6 rad"),
        ("[0.6, 3.6, 1.8, 0.4, 0.3, 0.5]", r"qf puts joint 4 \('j2s6s200_joint_5'\) at 0.3 rad"),
    ],
)
def test_a_pose_outside_the_limits_is_refused_in_one_line(kinova, qf, message):
    sc = scenario_from_yaml(SCENARIO.format(model=KINOVA, qf=qf))
    with pytest.raises(ValueError, match=message) as info:
        check_limits(sc, kinova)
    assert "\n" not in str(info.value) and "trajectory.qf" in str(info.value)
