"""The trajectory and disturbance signals."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.scenario.signals import P9, TrajectorySpec, make_trajectory, reference_at


def test_trajectory_source_matches_closed_form():
    spec = TrajectorySpec()
    pp = make_trajectory(spec, 4.0)
    for t in (0.0, 0.3, 1.0, 1.7, 2.0, 3.0):
        closed = reference_at(spec, t)
        drake = np.array([pp.EvalDerivative(t, k).ravel() for k in range(5)])
        np.testing.assert_allclose(drake, closed, rtol=1e-9, atol=1e-9)
    # smooth to the 4th derivative at both ends: p(s) itself, and Drake's
    # polynomial just inside the motion (reference_at clamps outside it)
    poly = np.polynomial.Polynomial(P9)
    assert poly(0.0) == 0.0 and poly(1.0) == pytest.approx(1.0, abs=1e-12)
    for k in range(1, 5):
        assert poly.deriv(k)(0.0) == 0.0
        assert poly.deriv(k)(1.0) == pytest.approx(0.0, abs=1e-9)
        assert np.max(np.abs(pp.EvalDerivative(1e-12, k))) < 1e-6
        assert np.max(np.abs(pp.EvalDerivative(2.0 - 1e-12, k))) < 1e-6
    assert poly.deriv(5)(1.0) != 0.0  # and not smoother: the 9th-order rule is the minimal one


def test_disturbance_sides():
    from fjr_drake.scenario.signals import DisturbanceSpec

    link, motor, both = (DisturbanceSpec(side=s) for s in ("link", "motor", "both"))
    assert link.on_link and not link.on_motor and DisturbanceSpec().side == "link"
    assert motor.on_motor and not motor.on_link and both.on_link and both.on_motor
    torque = np.array([[1.0, 2.0], [3.0, 4.0]])  # (2, T)
    np.testing.assert_array_equal(motor.sides(torque), np.vstack([0 * torque, torque]))
    np.testing.assert_array_equal(both.sides(torque[:, 0]), [1.0, 3.0, 1.0, 3.0])
    with pytest.raises(ValueError, match=r"disturbance\.side"):
        DisturbanceSpec(side="base")
