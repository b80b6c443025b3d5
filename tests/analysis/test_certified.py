"""Whether a run stayed where the certificate holds, on hand-made logs."""

from __future__ import annotations

import math

import numpy as np

from fjr_drake.analysis.certified import (
    box_usage,
    certificate_fields,
    joint_box_usage,
    plant_in_design_range,
)
from fjr_drake.design.spec import DesignSpec


def test_speed_usage_is_the_peak_over_the_bound():
    q2 = np.zeros(3)
    dq = np.array([[1.0, -4.0, 2.0], [0.0, 6.0, -12.0]])
    usage = box_usage(q2, dq, (-math.pi, math.pi), (8.0, 12.0))
    assert usage == {"q2": 0.0, "dq1": 0.5, "dq2": 1.0}


def test_q2_usage_is_taken_modulo_a_turn_on_a_partial_range():
    dq = np.zeros((2, 2))
    # range [0, pi/2]: middle pi/4, half-width pi/4; 2 pi + pi/2 is the edge, pi/4 the middle
    usage = box_usage(
        np.array([math.pi / 4, 2 * math.pi + math.pi / 2]), dq, (0, math.pi / 2), (1, 1)
    )
    assert usage["q2"] == 1.0 or abs(usage["q2"] - 1.0) < 1e-12
    outside = box_usage(np.array([math.pi]), dq[:, :1], (0, math.pi / 2), (1, 1))
    assert outside["q2"] == 3.0 or abs(outside["q2"] - 3.0) < 1e-12


def _log(q2, dq):
    """An 8-row log of the paper's arm with these q2 (N,) and dq (2, N)."""
    q2, dq = np.atleast_1d(q2), np.asarray(dq, float)
    x = np.zeros((8, q2.size))
    x[1], x[4:6] = q2, dq
    return x


def test_fields_of_a_run():
    spec = DesignSpec()
    inside = certificate_fields(_log(np.zeros(2), np.ones((2, 2))), 1.0, 1.0, spec)
    assert inside["in_certified_box"] and inside["plant_certified"]
    fast = certificate_fields(_log(np.zeros(2), [[9.0, 0.0], [0.0, 0.0]]), 1.2, 1.0, spec)
    assert not fast["in_certified_box"] and not fast["plant_certified"]
    nan = certificate_fields(_log(np.array([np.nan]), np.zeros((2, 1))), 1.0, 1.0, spec)
    assert not nan["in_certified_box"]


def test_joint_box_of_an_arm_of_n_joints():
    """Every joint's angle against its range (from the middle) and speed against its bound."""
    q = np.array([[0.0, 0.5], [-1.0, -1.0], [2.0, 2.5]])
    dq = np.array([[0.0, 1.0], [0.0, -2.0], [0.5, 0.0]])
    ranges = np.array([[-1.0, 1.0], [-2.0, 0.0], [-np.pi, np.pi]])
    usage = joint_box_usage(q, dq, ranges, [2.0, 4.0, 1.0])
    assert usage == {"q": 0.5, "dq": 0.5}  # joint 1 at half its half-width; a full turn is 0
    assert joint_box_usage(q, 3 * dq, ranges, [2.0, 4.0, 1.0])["dq"] == 1.5


def test_plant_in_design_range():
    assert plant_in_design_range(1.1, 0.9, [0.8, 1.2], [0.8, 1.2])
    assert not plant_in_design_range(1.3, 1.0, [0.8, 1.2], [0.8, 1.2])
