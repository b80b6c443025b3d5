"""The discrete-time controller as a pure function (`laws.discrete`): its state, its
discretisation, the speed estimate, the delay and its prediction, the torque limit, and
its genericity (the tracer, batches, AutoDiffXd)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from scipy.integrate import solve_ivp

from fjr_drake.codegen.functions import discrete_function
from fjr_drake.codegen.tape import compiler
from fjr_drake.design.period import improved_gain, improved_gains
from fjr_drake.laws.backstepping import BacksteppingConstants
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.laws.discrete import (
    DiscreteLaw,
    Sampling,
    _advance_reference,
    _predict,
    _sensed,
    discrete_step,
    initial_state,
    measurement_size,
    state_layout,
)
from fjr_drake.laws.improved import improved_law
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.signals import TrajectorySpec, reference_at

NOMINAL = ArmParams()
T = 1e-3
MODES = {
    "sensor": Sampling(T),
    "sensor, delay": Sampling(T, delay_samples=1),
    "difference": Sampling(T, speed="difference"),
    "difference, filter, delay": Sampling(
        T, speed="difference", speed_filter=500.0, delay_samples=1
    ),
}
needs_cc = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def laws(gain):
    g = improved_gains(control_period=T)
    return {
        "proposed": (BacksteppingConstants(), gain),
        "baseline": (BaselineConstants(), None),
        "improved": (g, improved_gain(g)),
    }


def _law(laws, controller, sampling):
    constants, gain = laws[controller]
    return DiscreteLaw(controller, NOMINAL, constants, gain, sampling)


def _rest(q=(math.pi, math.pi / 2)):
    q = np.asarray(q, float)
    x = dyn.static_equilibrium(q, NOMINAL)
    ref = np.concatenate([q, np.zeros(8)])
    return x, ref


def test_sampling_is_checked():
    with pytest.raises(ValueError, match="period"):
        Sampling(0.0)
    with pytest.raises(ValueError, match="speed"):
        Sampling(T, speed="encoder")
    with pytest.raises(ValueError, match="delay_samples"):
        Sampling(T, delay_samples=2)
    with pytest.raises(ValueError, match="speed_filter"):
        Sampling(T, speed_filter=-1.0)


def test_a_law_needs_its_constants_and_one_limit_per_joint(laws):
    with pytest.raises(TypeError, match="ImprovedGains"):
        DiscreteLaw("improved", NOMINAL, BaselineConstants(), None, Sampling(T))
    with pytest.raises(ValueError, match="torque_limit"):
        _law(laws, "proposed", Sampling(T, torque_limit=(10.0,)))


def test_the_state_holds_what_the_mode_needs(laws):
    layout = state_layout(_law(laws, "improved", MODES["difference, filter, delay"]))
    assert (layout.angles.stop - layout.angles.start, layout.speeds.stop - layout.speeds.start) == (
        4,
        4,
    )
    assert layout.pending.stop - layout.pending.start == 2
    assert layout.size == 4 + 4 + 16 + 2 + 2
    layout = state_layout(_law(laws, "proposed", MODES["sensor"]))
    assert layout.size == 2  # the held torque only: the paper's law has no state
    assert measurement_size(_law(laws, "proposed", MODES["sensor"])) == 8
    assert measurement_size(_law(laws, "proposed", MODES["difference"])) == 4


@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("controller", ["proposed", "baseline", "improved"])
def test_at_rest_on_the_reference_the_drive_holds_the_arm(laws, controller, mode):
    """The nominal arm at rest at the final pose: from the first measurement on, the
    drive holds the torque that holds the arm, K (theta - q) = G(q), and its state does
    not move (the bumpless start and a rest point of the step)."""
    law = _law(laws, controller, MODES[mode])
    x, ref = _rest()
    y = x[: measurement_size(law)]
    w = initial_state(law, y, ref)
    for _ in range(50):
        u, w_next = discrete_step(law, y, ref, w)
        np.testing.assert_allclose(u, dyn.equilibrium_torque(x[:2], NOMINAL), atol=1e-9)
        np.testing.assert_allclose(w_next, w, atol=1e-9)
        w = w_next


def test_the_improved_laws_state_is_its_forward_euler_step_with_the_held_torque(laws):
    """z_k+1 = z_k + T dz/dt(x_k, z_k) with the motor observer integrating the torque
    held over [t_k, t_k+1): here the clipped one."""
    spec = TrajectorySpec()
    ref = reference_at(spec, 0.83).ravel()
    x = dyn.static_equilibrium(ref[:2] + np.array([0.02, -0.03]), NOMINAL)
    x[4:] = [0.5, -0.4, 0.7, -0.2]
    limit = (20.0, 5.0)
    law = _law(laws, "improved", Sampling(T, torque_limit=limit))
    layout = state_layout(law)
    w = initial_state(law, x, ref)
    z = w[layout.law] + np.linspace(-3.0, 3.0, layout.law.stop - layout.law.start)
    w[layout.law] = z
    u, w_next = discrete_step(law, x, ref, w)
    g, gain = laws["improved"]
    tau, _, _ = improved_law(x, ref, z, NOMINAL, gain, g)
    held = np.clip(tau, -np.array(limit), np.array(limit))
    assert np.any(held != tau)  # the limit is active: the test is not vacuous
    np.testing.assert_array_equal(u, held)
    _, zdot, _ = improved_law(x, ref, z, NOMINAL, gain, g, held, 1.0)
    np.testing.assert_allclose(w_next[layout.law], z + T * zdot, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(w_next[layout.held], held)


def test_the_baselines_integral_is_the_sum_of_its_errors(laws):
    law = _law(laws, "baseline", Sampling(T))
    layout = state_layout(law)
    x, ref = _rest()
    x = x + np.array([0.0, 0.0, 0.01, -0.02, 0.0, 0.0, 0.1, 0.2])
    w = initial_state(law, x, ref)
    w[layout.law] = [0.5, -0.25]
    u, w_next = discrete_step(law, x, ref, w)
    tau, err = baseline_torque(x, ref, w[layout.law], NOMINAL, BaselineConstants())
    np.testing.assert_array_equal(u, tau)
    np.testing.assert_allclose(w_next[layout.law], w[layout.law] + T * err, rtol=1e-15)


def _free_motion(x0, u, t):
    """The nominal arm under a constant torque u, at the times t (a tight RK)."""
    sol = solve_ivp(
        lambda _, x: dyn.state_derivative(x, u, NOMINAL), (t[0], t[-1]), x0, t_eval=t,
        method="DOP853", rtol=1e-12, atol=1e-12,
    )  # fmt: skip
    return sol.y


def test_the_angle_difference_is_advanced_by_the_models_acceleration(laws):
    """On the nominal arm, the backward difference lags by half a period (an error of
    T/2 times the acceleration, halved with the period); carried by the model's
    acceleration under the held torque, the estimate is the speed at the sample to
    O(T^2) (a quarter at half the period)."""
    x0, _ = _rest((0.3, 0.6))
    x0[4:] = [1.0, -2.0, 1.5, -1.0]
    u = np.array([40.0, 5.0])
    errors = {False: [], True: []}
    for period in (T, T / 2):
        states = _free_motion(x0, u, np.array([0.0, period, 2 * period]))
        for speed_model in (False, True):
            sampling = Sampling(period, speed="difference", speed_model=speed_model)
            law = _law(laws, "proposed", sampling)
            layout = state_layout(law)
            w = np.zeros(layout.size)
            w[layout.angles], w[layout.speeds], w[layout.held] = states[:4, 1], states[4:, 1], u
            # the step at t_2 from the sample at t_1 (angles and speed exact there)
            x, _, _ = _sensed(law, states[:4, 2], w, layout)
            errors[speed_model].append(np.max(np.abs(x[4:] - states[4:, 2])))
        if period == T:
            acc = np.max(np.abs(dyn.state_derivative(states[:, 2], u, NOMINAL)[4:]))
            assert 0.3 * T * acc < errors[False][0] < 0.7 * T * acc
            assert errors[True][0] < 0.15 * errors[False][0]
    assert 1.8 < errors[False][0] / errors[False][1] < 2.2
    assert 3.5 < errors[True][0] / errors[True][1] < 4.5


def test_the_filter_is_a_first_order_low_pass_of_the_difference(laws):
    law = _law(
        laws, "proposed", Sampling(T, speed="difference", speed_filter=500.0, speed_model=False)
    )
    beta = law.sampling.filter_gain
    assert beta == pytest.approx(1.0 - math.exp(-0.5))
    layout = state_layout(law)
    x, ref = _rest()
    w = initial_state(law, x[:4], ref)
    step = np.array([1e-3, 0.0, 0.0, 0.0])  # one sample's move of q1: a difference of 1 rad/s
    _, w = discrete_step(law, x[:4] + step, ref, w)
    np.testing.assert_allclose(w[layout.speeds], beta * step / T, rtol=1e-12)
    _, w = discrete_step(law, x[:4] + step, ref, w)
    np.testing.assert_allclose(w[layout.speeds], (1 - beta) * beta * step / T, rtol=1e-12)


def test_the_prediction_is_the_nominal_arm_one_period_on(laws):
    """With one sample of delay the law is evaluated at x_k+1|k (Heun's rule on the
    nominal model under the held torque: an error of O(T^3), 8 times smaller at half
    the period) and r_k+1|k (the reference's Taylor series: exact for a polynomial of
    degree 4)."""
    law = _law(laws, "proposed", Sampling(T, delay_samples=1))
    x0, _ = _rest((0.3, 0.6))
    x0[4:] = [1.0, -2.0, 1.5, -1.0]
    u = np.array([40.0, 5.0])
    errors = []
    for period in (T, T / 2):
        truth = _free_motion(x0, u, np.array([0.0, period]))[:, 1]
        sampled = replace(law, sampling=replace(law.sampling, period=period))
        errors.append(np.max(np.abs(_predict(sampled, x0, u, np.zeros(0)) - truth)))
    assert errors[0] < 1e-3 and errors[0] / errors[1] > 6.0
    c = np.array([[0.3, 1.0, -2.0, 0.5, 4.0], [-0.1, 0.2, 1.5, -3.0, 2.0]])  # q_d = sum c_i t^i

    def ref(t):
        return np.concatenate([
            [sum(c[j, i] * math.perm(i, d) * t ** (i - d) for i in range(d, 5)) for j in range(2)]
            for d in range(5)
        ])  # fmt: skip

    np.testing.assert_allclose(_advance_reference(ref(0.2), T), ref(0.2 + T), rtol=1e-12)


def test_without_the_prediction_a_delayed_step_applies_the_samples_own_law(laws):
    x, ref = _rest((0.3, 0.6))
    x[4:] = [1.0, -2.0, 1.5, -1.0]
    plain = _law(laws, "proposed", Sampling(T))
    late = _law(laws, "proposed", Sampling(T, delay_samples=1, predict=False))
    w = initial_state(late, x, ref)
    u0, w1 = discrete_step(late, x, ref, w)
    np.testing.assert_array_equal(u0, w[state_layout(late).pending])  # what waited
    tau, _ = discrete_step(plain, x, ref, initial_state(plain, x, ref))
    np.testing.assert_array_equal(w1[state_layout(late).pending], tau)  # what now waits


@needs_cc
@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("controller", ["proposed", "baseline", "improved"])
def test_the_traced_step_is_the_functions_arithmetic(laws, controller, mode):
    law = _law(laws, controller, replace(MODES[mode], torque_limit=(60.0, math.inf)))
    step, init = discrete_function(law)
    rng = np.random.default_rng(7)
    ny, nw = measurement_size(law), state_layout(law).size
    ref = reference_at(TrajectorySpec(), 0.7).ravel()
    for _ in range(5):
        x, _ = _rest(rng.uniform(-1, 1, 2))
        x += rng.normal(size=8) * 0.05
        w = np.asarray(initial_state(law, x[:ny], ref), float) + rng.normal(size=nw)
        u, w_next = discrete_step(law, x[:ny], ref, w)
        out = step(np.concatenate([x[:ny], ref, w]))
        np.testing.assert_allclose(out[:2], u, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(out[2:], w_next, rtol=1e-13, atol=1e-11)
        w0 = init(np.concatenate([x[:ny], ref]))
        np.testing.assert_allclose(w0, initial_state(law, x[:ny], ref), rtol=1e-13, atol=1e-12)


def test_the_step_is_generic_over_batches_and_autodiff(laws):
    law = _law(laws, "improved", MODES["difference, filter, delay"])
    ny, nw = measurement_size(law), state_layout(law).size
    rng = np.random.default_rng(2)
    ref = reference_at(TrajectorySpec(), 0.7).ravel()
    x, _ = _rest((0.4, 0.2))
    w = np.asarray(initial_state(law, x[:ny], ref), float) + rng.normal(size=nw) * 0.1
    u, w_next = discrete_step(law, x[:ny], ref, w)
    Y = np.stack([x[:ny], x[:ny] + 1e-4, x[:ny] - 2e-4], axis=1)
    W = np.stack([w, w * 1.01, w * 0.99], axis=1)
    U, W_next = discrete_step(law, Y, np.stack([ref] * 3, axis=1), W)
    for k in range(3):
        u_k, w_k = discrete_step(law, Y[:, k], ref, W[:, k])
        np.testing.assert_allclose(U[:, k], u_k, rtol=1e-12)
        np.testing.assert_allclose(W_next[:, k], w_k, rtol=1e-12, atol=1e-12)
    ya = np.array([AutoDiffXd(v, np.eye(ny)[i]) for i, v in enumerate(x[:ny])])
    _, w_a = discrete_step(law, ya, ref, w)
    pending = state_layout(law).pending  # computed from y_k: it carries the derivatives
    assert all(isinstance(v, AutoDiffXd) for v in w_a[pending])
    np.testing.assert_allclose([v.value() for v in w_a[pending]], w_next[pending], rtol=1e-12)
    np.testing.assert_array_equal(u, w[state_layout(law).pending])
