"""The improved law as a pure function: its derivative terms against finite differences
(away from zero error), its observers, its rest point under constant loads, the bumpless
start, and its genericity over the scalar types."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.symbolic import Expression, Variable
from scipy.integrate import solve_ivp

from fjr_drake.design.period import improved_gain, improved_gains
from fjr_drake.laws.improved import (
    IMPROVED_STATE_SIZE,
    ImprovedConstants,
    asymmetric_rate,
    improved_law,
    initial_observer_state,
)
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.signals import TrajectorySpec, reference_at

NOMINAL = ArmParams()
SPEC = TrajectorySpec()
T0 = 0.83  # s, inside the motion: every derivative of the reference is non-zero


@pytest.fixture(scope="module")
def law():
    gains = improved_gains()
    return improved_gain(gains), gains


def _ref(t):
    return reference_at(SPEC, T0 + t).ravel()


def _state_away_from_zero_error():
    """A state at T0 with e, de, e1 and e2 all clearly non-zero."""
    q_d, dq_d = reference_at(SPEC, T0)[0], reference_at(SPEC, T0)[1]
    q = q_d + np.array([0.03, -0.05])
    dq = dq_d + np.array([-0.4, 0.7])
    theta = dyn.static_equilibrium(q, NOMINAL)[2:4] + np.array([0.01, -0.02])
    dtheta = dq + np.array([0.5, -0.3])
    return np.concatenate([q, theta, dq, dtheta])


def test_constants_are_checked():
    with pytest.raises(ValueError, match=r"improved\.rho"):
        ImprovedConstants(rho=0.0)
    with pytest.raises(ValueError, match="lmi_rule"):
        ImprovedConstants(lmi_rule="fast")
    with pytest.raises(ValueError, match=r"improved\.period"):
        ImprovedConstants(period=-1e-3)


def test_asymmetric_estimate_grows_slowly_and_falls_fast(law):
    _, g = law
    width = g.switch_width
    ref = np.array([5.0])
    # moving away from its reference towards a larger load: the onset rate k_on
    rate = asymmetric_rate(np.array([10.0]), np.array([100.0]), ref, g)[0]
    assert rate == pytest.approx(g.k_onset * 90.0, rel=1e-3)
    # the load gone, the estimate above its reference and the load: the release rate k_rel
    rate = asymmetric_rate(np.array([100.0]), np.array([5.0]), ref, g)[0]
    assert rate == pytest.approx(-g.k_release * 95.0, rel=1e-6)
    # at x = (d_hat - d_ref) (d_f - d_hat) = 0 the switch is half-way
    rate = asymmetric_rate(np.array([5.0]), np.array([5.0 + width]), ref, g)[0]
    assert rate == pytest.approx(0.5 * (g.k_onset + g.k_release) * width)


def test_asymmetric_estimate_is_unbiased_by_noise(law):
    """Zero-mean noise on the observer's output leaves the estimate at the load: the
    switch is odd in the deviations from it. The switch towards zero (x = d_hat (d_f -
    d_hat), the law before issue 20) turns the same noise into a bias towards zero of
    the order of the noise (the negative control)."""
    _, g = law
    load, sigma, period, n = 40.0, 2.0, 1e-3, 40_000  # 2 N m: k_f M at 1e-2 rad/s
    noise = np.random.default_rng(0).standard_normal(n) * sigma

    def run(reference: bool) -> float:
        d_hat = d_ref = np.array([load])
        kept = []
        for k in range(n):
            d_f = np.array([load + noise[k]])
            if reference:
                rate = asymmetric_rate(d_hat, d_f, d_ref, g)
            else:  # the reference at zero: the switch on the sign of d_hat (d_f - d_hat)
                rate = asymmetric_rate(d_hat, d_f, np.zeros(1), g)
            d_ref = d_ref + period * g.k_reference * (d_f - d_ref)
            d_hat = d_hat + period * rate
            kept.append(d_hat[0])
        return float(np.mean(kept[n // 4 :]) - load)

    assert abs(run(reference=True)) < 0.02 * sigma
    assert run(reference=False) < -0.5 * sigma


def _derivative(f, h):
    """d/dt at 0 of a function known at -2h, -h, h, 2h (`f[t]`): the 4th-order central
    difference (the 2nd-order one is off by ~h^2 / 6 times the third derivative:
    1.5e-6 on du_f1 at h = 1e-5, measured)."""
    return (-f[2 * h] + 8.0 * f[h] - 8.0 * f[-h] + f[-2 * h]) / (12.0 * h)


def _nominal_links_with_load(x0, d_hat, ddtheta, h):
    """q, dq of the nominal link model (13) with the load d_hat, the motors moving as
    theta(t) = theta0 + dtheta0 t + ddtheta t^2 / 2, at 0, +-h and +-2h."""
    q0, theta0, dq0, dtheta0 = dyn.split_state(x0)

    def motors(t):
        return theta0 + dtheta0 * t + 0.5 * ddtheta * t * t, dtheta0 + ddtheta * t

    def rhs(t, y):
        theta, _ = motors(t)
        return np.concatenate([y[2:], dyn.link_acceleration(y[:2], y[2:], theta, NOMINAL, d_hat)])

    states = {}
    for t1 in (-2 * h, -h, h, 2 * h):
        sol = solve_ivp(rhs, (0.0, t1), np.concatenate([q0, dq0]), method="DOP853",
                        rtol=1e-13, atol=1e-14)  # fmt: skip
        y = sol.y[:, -1]
        theta, dtheta = motors(t1)
        states[t1] = np.concatenate([y[:2], theta, y[2:], dtheta])
    states[0.0] = x0
    return states


def test_derivative_terms_against_finite_differences(law):
    """du_f1 and du_f2 (the jets of the nominal model with d_hat held) are the time
    derivatives of u_f1 and u_f2 along that model, whatever the motor acceleration."""
    gain, g = law
    x0 = _state_away_from_zero_error()
    # d_hat = (12, -7) N m; d_ref, d_s elsewhere (the jets hold d_hat, nothing else)
    z = np.array(
        [0.3, -0.2, 12.0, -7.0, 0.1, 0.05, 3.0, -2.0, 9.0, -4.0, 1.0, -1.0, 11.0, -6.0, 2.0, -1.0]
    )
    h = 1e-5
    for ddtheta in (np.zeros(2), np.array([40.0, -25.0])):
        states = _nominal_links_with_load(x0, z[2:4], ddtheta, h)
        diag = {t: improved_law(x, _ref(t), z, NOMINAL, gain, g)[2] for t, x in states.items()}
        assert np.min(np.abs(diag[0.0].e1)) > 1e-3 and np.min(np.abs(diag[0.0].s)) > 0.1
        du_f1 = _derivative({t: d.u_f1 for t, d in diag.items()}, h)
        du_f2 = _derivative({t: d.u_f2 for t, d in diag.items()}, h)
        np.testing.assert_allclose(diag[0.0].du_f1, du_f1, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(diag[0.0].du_f2, du_f2, rtol=1e-7, atol=1e-5)


def test_momentum_observers_filter_the_true_disturbances(law):
    """Along the true plant with constant loads on both sides (no acceleration measured),
    d/dt d_f = k_f (d - d_f) and d/dt d_f_m = k_f (d_m - d_f_m), d and d_m the torques the
    nominal (13) and (14) miss: here the loads and the model error at the state."""
    gain, g = law
    true = NOMINAL.perturbed(mass=1.2, stiffness=0.8, motor_inertia=1.1)
    ext, ext_m = np.array([30.0, -20.0]), np.array([-5.0, 8.0])
    x0 = _state_away_from_zero_error()
    z0 = np.array([0.3, -0.2, 12.0, -7.0, 0.1, 0.05, 3.0, -2.0, 9.0, -4.0, 1.0, -1.0, 0, 0, 0, 0.0])
    # the smoothed outputs start at the observers' own, so that they move slowly
    start = improved_law(x0, _ref(0.0), z0, NOMINAL, gain, g)[2]
    z0[12:14], z0[14:16] = start.d_f, start.d_f_m

    def rhs(t, y):
        x, z = y[:8], y[8:]
        tau, zdot, _ = improved_law(x, _ref(t), z, NOMINAL, gain, g)
        return np.concatenate([dyn.state_derivative(x, tau, true, ext, ext_m), zdot])

    h = 1e-5
    y0 = np.concatenate([x0, z0])
    ends = {0.0: y0}
    for t1 in (-2 * h, -h, h, 2 * h):
        ends[t1] = solve_ivp(rhs, (0.0, t1), y0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    diag = {t: improved_law(y[:8], _ref(t), y[8:], NOMINAL, gain, g)[2] for t, y in ends.items()}
    dd_f = _derivative({t: d.d_f for t, d in diag.items()}, h)
    dd_f_m = _derivative({t: d.d_f_m for t, d in diag.items()}, h)
    # the lumped torques at x0: (M dq)' - known part of (13) on the nominal model, etc.
    q, theta, dq, dtheta = dyn.split_state(x0)
    tau0 = improved_law(x0, _ref(0.0), z0, NOMINAL, gain, g)[0]
    xdot = dyn.state_derivative(x0, tau0, true, ext, ext_m)
    M, C = dyn.mass_matrix(q, NOMINAL), dyn.coriolis_matrix(q, dq, NOMINAL)
    dM = dyn.coriolis_matrix(q, dq, NOMINAL) + dyn.coriolis_matrix(q, dq, NOMINAL).T
    dp = dM @ dq + M @ xdot[4:6]
    known = dyn.stiffness(NOMINAL) * (theta - q) + C.T @ dq - dyn.gravity(q, NOMINAL)
    d = dp - known
    J, B = dyn.motor_inertia(NOMINAL), dyn.damping(NOMINAL)
    d_m = J * xdot[6:8] - (tau0 - B * dtheta - dyn.stiffness(NOMINAL) * (theta - q))
    np.testing.assert_allclose(dd_f, g.k_filter * (d - diag[0.0].d_f), rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(dd_f_m, g.k_filter * (d_m - diag[0.0].d_f_m), rtol=1e-6, atol=1e-4)


def test_dm_dt_is_c_plus_c_transposed():
    """The link observer rests on dM/dt = C + C^T for this C (so dp/dt needs no ddq)."""
    q, dq = np.array([0.4, 1.1]), np.array([0.7, -1.9])
    h = 1e-6
    dM = (dyn.mass_matrix(q + h * dq, NOMINAL) - dyn.mass_matrix(q - h * dq, NOMINAL)) / (2 * h)
    C = dyn.coriolis_matrix(q, dq, NOMINAL)
    np.testing.assert_allclose(dM, C + C.T, rtol=1e-8, atol=1e-9)


def test_zero_error_is_a_rest_point_under_constant_loads_and_model_error(law):
    """At q = q_d, at rest, with the estimates at the torques (13)-(14) miss, the true
    plant under the law does not move and the observers do not change: the law holds any
    constant load on either side, and any model error at rest, with zero error."""
    gain, g = law
    true = NOMINAL.perturbed(mass=1.3, stiffness=0.7, motor_inertia=1.2, damping=0.5)
    ext, ext_m = np.array([100.0, 100.0]), np.array([-60.0, 40.0])
    q = np.array([np.pi, np.pi / 2])
    k_t, k_n = dyn.stiffness(true), dyn.stiffness(NOMINAL)
    theta = q + (dyn.gravity(q, true) - ext) / k_t  # the links at rest
    d = dyn.gravity(q, NOMINAL) - k_n * (theta - q)  # what the nominal (13) misses
    tau_rest = k_t * (theta - q) - ext_m  # the torque that holds the true motors
    d_m = k_n * (theta - q) - tau_rest  # what the nominal (14) misses at that torque
    z = np.concatenate([-d / g.k_filter, d, -d_m / g.k_filter, d_m, d, d_m, d, d_m])
    x = np.concatenate([q, theta, np.zeros(4)])
    ref = np.concatenate([q, np.zeros(8)])
    tau, zdot, diag = improved_law(x, ref, z, NOMINAL, gain, g)
    np.testing.assert_allclose(tau, tau_rest, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(zdot, 0.0, atol=1e-9)
    np.testing.assert_allclose(dyn.state_derivative(x, tau, true, ext, ext_m), 0.0, atol=1e-9)
    np.testing.assert_allclose(diag.e1, 0.0, atol=1e-12)


def test_bumpless_start_gives_e1_zero(law):
    gain, g = law
    true = NOMINAL.perturbed(mass=1.3, stiffness=0.7)
    x0 = dyn.static_equilibrium(np.zeros(2), true)
    z0 = initial_observer_state(x0, NOMINAL, g)
    _, zdot, diag = improved_law(x0, np.zeros(10), z0, NOMINAL, gain, g)
    np.testing.assert_allclose(diag.e1, 0.0, atol=1e-12)
    np.testing.assert_allclose(diag.d_f, diag.d_hat, atol=1e-12)
    np.testing.assert_allclose(zdot[2:4], 0.0, atol=1e-9)  # the estimate
    np.testing.assert_allclose(zdot[8:10], 0.0, atol=1e-9)  # its reference
    np.testing.assert_allclose(zdot[12:14], 0.0, atol=1e-9)  # the smoothed output


def test_motor_observer_integrates_the_applied_torque(law):
    gain, g = law
    x = _state_away_from_zero_error()
    z = np.linspace(-1.0, 1.0, IMPROVED_STATE_SIZE)
    tau, zdot, _ = improved_law(x, _ref(0.0), z, NOMINAL, gain, g)
    applied = tau + np.array([3.0, -4.0])
    tau_a, zdot_a, _ = improved_law(x, _ref(0.0), z, NOMINAL, gain, g, applied, 1.0)
    np.testing.assert_array_equal(tau_a, tau)  # tau does not depend on the applied torque
    np.testing.assert_allclose(zdot_a[4:6] - zdot[4:6], [3.0, -4.0], rtol=1e-12)
    np.testing.assert_array_equal(zdot_a[:4], zdot[:4])
    np.testing.assert_array_equal(zdot_a[6:], zdot[6:])
    _, zdot_0, _ = improved_law(x, _ref(0.0), z, NOMINAL, gain, g, applied, 0.0)
    np.testing.assert_allclose(zdot_0, zdot, rtol=1e-14)


def test_law_is_generic_over_autodiff_expression_and_batches(law):
    gain, g = law
    rng = np.random.default_rng(3)
    x, ref = _state_away_from_zero_error(), _ref(0.0)
    z = rng.uniform(-5, 5, IMPROVED_STATE_SIZE)
    tau, zdot, _ = improved_law(x, ref, z, NOMINAL, gain, g)
    xa = np.array([AutoDiffXd(v, np.eye(8)[i]) for i, v in enumerate(x)])
    tau_a, zdot_a, _ = improved_law(xa, ref, z, NOMINAL, gain, g)

    def values(entries):  # an entry that does not depend on x stays a float
        return [t.value() if isinstance(t, AutoDiffXd) else t for t in entries]

    np.testing.assert_allclose(values(tau_a), tau, rtol=1e-12)
    np.testing.assert_allclose(values(zdot_a), zdot, rtol=1e-12)
    v = Variable("z0")
    zs = np.array([Expression(v)] + [Expression(float(c)) for c in z[1:]])
    # Drake's Expression NaN-boxes its values; numpy's object loops report the flag left
    # by Drake's comparisons as "invalid value"
    with np.errstate(invalid="ignore"):
        tau_s, _, _ = improved_law(x, ref, zs, NOMINAL, gain, g)
    np.testing.assert_allclose([t.Evaluate({v: z[0]}) for t in tau_s], tau, rtol=1e-9)
    # a batch of 3 states: the columns are the single evaluations
    X = np.stack([x, x + 0.01, x - 0.02], axis=1)
    Z = np.stack([z, 2 * z, -z], axis=1)
    R = np.stack([ref] * 3, axis=1)
    tau_b, zdot_b, _ = improved_law(X, R, Z, NOMINAL, gain, g)
    for k in range(3):
        t_k, z_k, _ = improved_law(X[:, k], ref, Z[:, k], NOMINAL, gain, g)
        np.testing.assert_allclose(tau_b[:, k], t_k, rtol=1e-12)
        np.testing.assert_allclose(zdot_b[:, k], z_k, rtol=1e-12)
