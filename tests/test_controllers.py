"""The control laws as pure functions: CE derivatives, batching, variants, baseline rule."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake import ArmParams
from fjr_drake import dynamics as dyn
from fjr_drake.controllers.backstepping import (
    BacksteppingConstants,
    backstepping_torque,
    fictitious_control,
)
from fjr_drake.controllers.baseline import (
    BaselineConstants,
    baseline_torque,
    best_omega,
    feedforward_torque,
    least_damping_ratio,
)
from fjr_drake.diagram import load_gain, simulate
from fjr_drake.jet import Jet, deriv1, deriv2, jet_array, value
from fjr_drake.scenario import Scenario
from fjr_drake.trajectory import P9, TrajectorySpec, make_trajectory, reference_at

NOMINAL = ArmParams()


@pytest.fixture(scope="module")
def gain():
    return load_gain(Scenario())


@pytest.fixture(scope="module")
def motion_log(gain):
    """A nominal run without disturbance, logged at 1 ms, up to 1.5 s (inside the motion),
    integrated tightly so that finite differences of the log are accurate."""
    sc = Scenario(t_end=1.5)
    sc.disturbance.shape = "none"
    sc.simulator.integration_scheme = "runge_kutta5"
    sc.simulator.accuracy = 1e-10
    return simulate(sc, gain=gain)


def test_jet_rules_match_finite_differences():
    def f(t):
        return dyn.sin(t) * t**3 / (1.0 + t * t) + dyn.sqrt(t) * dyn.cos(2.0 * t)

    j = f(Jet(0.7, 1.0, 0.0))
    h = 1e-4
    assert j.v == pytest.approx(f(0.7))
    assert j.d1 == pytest.approx((f(0.7 + h) - f(0.7 - h)) / (2 * h), rel=1e-7)
    assert j.d2 == pytest.approx((f(0.7 + h) - 2 * f(0.7) + f(0.7 - h)) / h**2, rel=1e-5)


def test_ce_derivatives_match_finite_differences_along_a_run(motion_log, gain):
    """d/dt u_f1 and d2/dt2 u_f1 from jets equal finite differences of u_f1 along the log."""
    r = motion_log
    c = BacksteppingConstants()
    _, diag = backstepping_torque(r.x, r.reference, NOMINAL, gain, c)
    u, du = diag["u_f1"], diag["du_f1"]
    dt = r.t[1] - r.t[0]
    fd1 = (u[:, 2:] - u[:, :-2]) / (2 * dt)
    fd2 = (u[:, 2:] - 2 * u[:, 1:-1] + u[:, :-2]) / dt**2
    # d2 u_f1 from jets, evaluated at the same samples
    q, theta, dq, dtheta = dyn.split_state(r.x)
    a = dyn.link_acceleration(q, dq, theta, NOMINAL)
    da = deriv1(
        dyn.link_acceleration(jet_array(q, dq), jet_array(dq, a), jet_array(theta, dtheta), NOMINAL)
    )
    ref = r.reference
    refs = (
        jet_array(ref[0:2], ref[2:4], ref[4:6]),
        jet_array(ref[2:4], ref[4:6], ref[6:8]),
        jet_array(ref[4:6], ref[6:8], ref[8:10]),
    )
    f = fictitious_control(
        jet_array(q, dq, a), jet_array(dq, a, da), refs, NOMINAL, gain, c.lam, 1.0
    )
    np.testing.assert_allclose(value(f["u_f1"]), u, rtol=1e-12, atol=1e-12)
    scale1, scale2 = np.max(np.abs(du)), np.max(np.abs(deriv2(f["u_f1"])))
    assert scale1 > 1.0 and scale2 > 1.0  # the motion really moves u_f1
    assert np.max(np.abs(fd1 - du[:, 1:-1])) < 1e-4 * scale1
    assert np.max(np.abs(fd2 - deriv2(f["u_f1"])[:, 1:-1])) < 1e-3 * scale2


def test_batched_torque_equals_single(gain):
    rng = np.random.default_rng(5)
    x = (
        dyn.static_equilibrium(np.array([0.4, 0.9]), NOMINAL)[:, None]
        + rng.normal(size=(8, 7)) * 0.05
    )
    ref = rng.normal(size=(10, 7))
    for c in (BacksteppingConstants(), BacksteppingConstants.paper_robust_defaults()):
        batch, _ = backstepping_torque(x, ref, NOMINAL, gain, c)
        for k in range(7):
            single, _ = backstepping_torque(x[:, k], ref[:, k], NOMINAL, gain, c)
            np.testing.assert_allclose(batch[:, k], single, rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("variant", ["combined", "ce", "paper_robust"])
def test_equilibrium_torque_holds_gravity(gain, variant):
    """At rest on the reference with theta at the static equilibrium, the CE laws give G(q)."""
    pose = np.array([0.3, -0.7])
    x = dyn.static_equilibrium(pose, NOMINAL)
    ref = np.concatenate([pose, np.zeros(8)])
    c = (
        BacksteppingConstants.paper_robust_defaults()
        if variant == "paper_robust"
        else BacksteppingConstants(variant=variant)
    )
    tau, diag = backstepping_torque(x, ref, NOMINAL, gain, c)
    np.testing.assert_allclose(diag["e1"], 0.0, atol=1e-12)
    if variant != "paper_robust":
        np.testing.assert_allclose(tau, dyn.gravity(pose, NOMINAL), rtol=1e-10)
    else:  # III.C as written has no model term: zero error gives zero torque
        np.testing.assert_allclose(tau, 0.0, atol=1e-9)


def test_robust_terms_change_the_combined_law(gain):
    x = dyn.static_equilibrium(np.array([0.3, 0.2]), NOMINAL) + 0.01
    ref = np.concatenate([[0.3, 0.2], np.zeros(8)])
    combined, _ = backstepping_torque(x, ref, NOMINAL, gain, BacksteppingConstants())
    ce, _ = backstepping_torque(x, ref, NOMINAL, gain, BacksteppingConstants(variant="ce"))
    assert np.max(np.abs(combined - ce)) > 1e-3


def test_bad_constants_raise():
    with pytest.raises(ValueError, match="variant"):
        BacksteppingConstants(variant="bogus")
    with pytest.raises(ValueError, match="alpha1"):
        BacksteppingConstants(alpha1=-1.0)
    with pytest.raises(ValueError, match="lam"):
        BacksteppingConstants(lam=[1.0])
    with pytest.raises(ValueError, match="omega"):
        BaselineConstants(omega=0.0)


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
