"""The baseline law: feed-forward and tuning rule (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.laws.baseline import (
    BaselineConstants,
    baseline_torque,
    best_omega,
    feedforward_torque,
    least_damping_ratio,
)
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.signals import TrajectorySpec, reference_at

NOMINAL = ArmParams()


def test_feedforward_is_exact_inverse_dynamics():
    """Along q_d with theta = theta_d the plant's accelerations are the desired ones."""
    spec = TrajectorySpec()
    for t in (0.4, 1.0, 1.6):
        r = reference_at(spec, t)
        ref = r.ravel()
        tau_ff, theta_d, dtheta_d = feedforward_torque(ref, NOMINAL)
        x = np.concatenate([r[0], theta_d, r[1], dtheta_d])
        xdot = dyn.state_derivative(x, tau_ff, NOMINAL)
        np.testing.assert_allclose(xdot[4:6], r[2], rtol=1e-9, atol=1e-9)
        tau, err = baseline_torque(x, ref, np.zeros(2), NOMINAL, BaselineConstants())
        np.testing.assert_allclose(tau, tau_ff, atol=1e-9)
        np.testing.assert_allclose(err, 0.0, atol=1e-12)


def test_baseline_default_follows_its_tuning_rule():
    pose = (np.pi, np.pi / 2)
    rule = best_omega(NOMINAL, pose)
    assert BaselineConstants().omega == pytest.approx(rule, rel=0.02)
    # the chosen bandwidth is better damped than half or twice of it, and stable
    zeta = least_damping_ratio(rule, NOMINAL, pose)
    assert zeta > 0.1
    assert zeta > least_damping_ratio(rule / 2, NOMINAL, pose)
    assert zeta > least_damping_ratio(rule * 2, NOMINAL, pose)
