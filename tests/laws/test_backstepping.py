"""The backstepping laws as pure functions (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.laws.backstepping import (
    LAWS,
    BacksteppingConstants,
    backstepping_torque,
)
from fjr_drake.laws.baseline import (
    BaselineConstants,
)
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.signals import TrajectorySpec, reference_at

NOMINAL = ArmParams()


def test_batched_torque_equals_single(gain):
    rng = np.random.default_rng(5)
    x = (
        dyn.static_equilibrium(np.array([0.4, 0.9]), NOMINAL)[:, None]
        + rng.normal(size=(8, 7)) * 0.05
    )
    ref = rng.normal(size=(10, 7))
    for law, c in (
        ("proposed", BacksteppingConstants()),
        ("paper_robust", BacksteppingConstants.paper_robust_defaults()),
    ):
        batch, _ = backstepping_torque(x, ref, NOMINAL, gain, c, law)
        for k in range(7):
            single, _ = backstepping_torque(x[:, k], ref[:, k], NOMINAL, gain, c, law)
            np.testing.assert_allclose(batch[:, k], single, rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("law", LAWS)
def test_equilibrium_torque_holds_gravity(gain, law):
    """At rest on the reference with theta at the static equilibrium, the CE laws give G(q)."""
    pose = np.array([0.3, -0.7])
    x = dyn.static_equilibrium(pose, NOMINAL)
    ref = np.concatenate([pose, np.zeros(8)])
    c = (
        BacksteppingConstants.paper_robust_defaults()
        if law == "paper_robust"
        else BacksteppingConstants()
    )
    tau, diag = backstepping_torque(x, ref, NOMINAL, gain, c, law)
    np.testing.assert_allclose(diag.e1, 0.0, atol=1e-12)
    if law != "paper_robust":
        np.testing.assert_allclose(tau, dyn.gravity(pose, NOMINAL), rtol=1e-10)
    else:  # III.C as written has no model term: zero error gives zero torque
        np.testing.assert_allclose(tau, 0.0, atol=1e-9)


def test_robust_terms_change_the_combined_law(gain):
    x = dyn.static_equilibrium(np.array([0.3, 0.2]), NOMINAL) + 0.01
    ref = np.concatenate([[0.3, 0.2], np.zeros(8)])
    combined, _ = backstepping_torque(x, ref, NOMINAL, gain, BacksteppingConstants())
    ce, _ = backstepping_torque(x, ref, NOMINAL, gain, BacksteppingConstants(), "ce")
    assert np.max(np.abs(combined - ce)) > 1e-3


def test_bad_constants_raise(gain):
    with pytest.raises(ValueError, match="variant"):
        BacksteppingConstants(variant="bogus")
    with pytest.raises(ValueError, match="law must be one of"):
        backstepping_torque(np.zeros(8), np.zeros(10), NOMINAL, None, BacksteppingConstants(), "x")
    with pytest.raises(ValueError, match="alpha1"):
        BacksteppingConstants(alpha1=-1.0)
    with pytest.raises(ValueError, match="lam"):
        BacksteppingConstants(lam=[1.0, -2.0])
    with pytest.raises(ValueError, match="alpha2 entries"):
        BacksteppingConstants(alpha2=[1.0, 0.0])
    # a per-joint constant must have one entry per joint of the arm it runs on (or one for all)
    x, ref = dyn.static_equilibrium(np.array([0.3, 0.2]), NOMINAL), np.zeros(10)
    with pytest.raises(ValueError, match="lam has 3 entries but the arm has 2 joints"):
        backstepping_torque(x, ref, NOMINAL, gain, BacksteppingConstants(lam=[1.0] * 3))


def test_one_value_of_a_per_joint_constant_serves_every_joint(gain):
    """lam: 40 (or [40]) and alpha1: [150, 150] are the same law as the defaults."""
    x = dyn.static_equilibrium(np.array([0.3, 0.2]), NOMINAL) + 0.01
    ref = np.concatenate([[0.3, 0.2], np.zeros(8)])
    want, _ = backstepping_torque(x, ref, NOMINAL, gain, BacksteppingConstants())
    for constants in (
        BacksteppingConstants(lam=40.0),
        BacksteppingConstants(lam=[40.0], alpha1=[150.0, 150.0], alpha2=[150.0]),
    ):
        got, _ = backstepping_torque(x, ref, NOMINAL, gain, constants)
        np.testing.assert_array_equal(got, want)
    other, _ = backstepping_torque(
        x, ref, NOMINAL, gain, BacksteppingConstants(alpha1=[150.0, 100.0])
    )
    assert np.max(np.abs(other - want)) > 1e-3
    with pytest.raises(ValueError, match="omega"):
        BaselineConstants(omega=0.0)


def _nominal_flow(x0, ref_at, t0, dt, p):
    """The state and reference after dt along the nominal model, as d/dt u_f2 assumes:
    dq/dt = the nominal link acceleration for the measured theta, no tau_ext, and theta
    moving at its measured speed (u_f2 does not depend on dtheta, so ddtheta is moot).
    Classical RK4 with 20 substeps."""
    x = np.array(x0, float)
    n = 20
    h = dt / n

    def rate(x):
        q, theta, dq, dtheta = dyn.split_state(x)
        return np.concatenate([dq, dtheta, dyn.link_acceleration(q, dq, theta, p), 0 * dtheta])

    for _ in range(n):
        k1 = rate(x)
        k2 = rate(x + 0.5 * h * k1)
        k3 = rate(x + 0.5 * h * k2)
        k4 = rate(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x, ref_at(t0 + dt)


@pytest.mark.parametrize("law", LAWS)
def test_du_f2_matches_finite_differences_away_from_zero_error(gain, law):
    """d/dt u_f2 of the law, robust terms included, equals the central difference of u_f2
    along the nominal flow, at states where e1 and e2 are far from zero (the boundary
    layers are not where the derivative is checked)."""
    spec = TrajectorySpec()
    c = (
        BacksteppingConstants.paper_robust_defaults()
        if law == "paper_robust"
        else (BacksteppingConstants())
    )
    rng = np.random.default_rng(11)

    def ref_at(t):
        return reference_at(spec, t).ravel()

    for _ in range(6):
        t0 = rng.uniform(0.3, 1.7)
        q_d = reference_at(spec, t0)[0]
        x = dyn.static_equilibrium(q_d + rng.normal(0, 0.05, 2), NOMINAL)
        x[2:4] += rng.normal(0, 0.05, 2)  # theta off u_f1: e1 of order 0.05 rad
        x[4:8] = rng.normal(0, 1.0, 4)
        _, diag = backstepping_torque(x, ref_at(t0), NOMINAL, gain, c, law)
        assert np.linalg.norm(diag.e1) > 0.01 and np.linalg.norm(diag.e2) > 0.1
        h = 1e-5
        values = []
        for dt in (h, -h):
            xh, rh = _nominal_flow(x, ref_at, t0, dt, NOMINAL)
            values.append(backstepping_torque(xh, rh, NOMINAL, gain, c, law)[1].u_f2)
        fd = (values[0] - values[1]) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(diag.du_f2))))
        np.testing.assert_allclose(diag.du_f2, fd, rtol=0, atol=1e-5 * scale)
