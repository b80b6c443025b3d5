"""The realism chain in the closed loop: the discrete controller, saturation, encoder,
noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_drake.laws.backstepping import BacksteppingConstants, backstepping_torque
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.realism import RealismSpec, noise_table, quantize_angles
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.diagram import build_diagram
from fjr_drake.sim.simulate import simulate
from fjr_drake.systems.controllers import DiscreteController

SHORT = 0.5  # s: the horizon of the closed-loop tests here


REALISM_SYSTEMS = {"sensor_noise", "add_noise", "encoder", "saturation"}


def _systems(scenario: Scenario) -> set[str]:
    return {s.get_name() for s in build_diagram(scenario).diagram.GetSystems()}


def _sampled(period: float, controller: str = "proposed", **realism) -> Scenario:
    spec = RealismSpec(control_period=period, **realism)
    return Scenario(controller=controller, realism=spec, t_end=SHORT)


@pytest.fixture(scope="module")
def continuous():
    return {c: simulate(Scenario(controller=c, t_end=SHORT)) for c in ("proposed", "baseline")}


def test_realism_is_off_by_default_and_adds_nothing():
    assert not RealismSpec().enabled
    assert not _systems(Scenario()) & REALISM_SYSTEMS
    every = RealismSpec.realistic_sensors(1e-3, torque_limit=[50.0, 50.0])
    assert _systems(Scenario(realism=every)) >= REALISM_SYSTEMS
    # a limit of .inf on both joints is no limit: no Saturation block
    assert "saturation" not in _systems(
        Scenario(realism=RealismSpec(torque_limit=[math.inf, math.inf]))
    )


@pytest.mark.parametrize("controller", ["proposed", "baseline", "improved"])
def test_a_sampled_controller_is_discrete_and_nothing_else_integrates(controller):
    """With a control period every controller is the discrete-time one: no continuous
    state of its own (the diagram's continuous states are the plant's 8), its state
    updated at the samples only."""
    parts = build_diagram(_sampled(1e-3, controller, **dict(speed="difference", delay_samples=1)))
    assert isinstance(parts.controller, DiscreteController)
    assert parts.controller.num_continuous_states() == 0
    assert parts.controller.num_discrete_state_groups() == 1
    context = parts.diagram.CreateDefaultContext()
    assert context.num_continuous_states() == 8


@pytest.mark.parametrize("controller", ["proposed", "baseline"])
def test_sampled_data_controller_converges_to_the_continuous_one(continuous, controller):
    ref = continuous[controller]
    dev = {}
    for rate in (10_000, 2_000):
        run = simulate(_sampled(1.0 / rate, controller))
        assert run.ok, run.error
        # the sampled run is logged every control period: compare on the 1 ms samples
        at = np.searchsorted(run.t, ref.t - 1e-12)
        np.testing.assert_allclose(run.t[at], ref.t, atol=1e-12)
        dev[rate] = float(np.max(np.abs(run.q[:, at] - ref.q)))
    # at 10 kHz the link angles (hence the tracking errors: same q_d) stay within
    # 1e-5 rad of the continuous run (measured: 2e-7 proposed, 4e-6 baseline, over
    # the motion to t = 0.5 s), and the gap shrinks like T (ratio 0.2 here)
    assert dev[10_000] < 1e-5
    assert dev[10_000] < 0.3 * dev[2_000]


def test_the_torque_log_is_the_torque_applied_at_the_logged_time(continuous, gain):
    """At 200 Hz against the 1 ms log: the log at t_k = 5 k ms is the torque the law
    computes from the state at t_k, the one the plant receives on [t_k, t_k+1); it is
    constant in between and changes exactly at the samples."""
    run = simulate(_sampled(5e-3))
    changes = np.flatnonzero(np.any(np.diff(run.tau, axis=1) != 0.0, axis=0)) + 1
    assert changes.size > 0
    assert np.all(changes % 5 == 0)
    samples = np.arange(0, run.t.size - 1, 5)
    law, _ = backstepping_torque(
        run.x[:, samples], run.reference[:, samples], ArmParams(), gain, BacksteppingConstants()
    )
    np.testing.assert_allclose(run.tau[:, samples], law, rtol=1e-9, atol=1e-9)
    # the controller's own record of its samples says the same
    np.testing.assert_allclose(run.samples["u"], law, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(run.samples["y"], run.x[:, samples], rtol=0, atol=0)
    # the first period holds the controller's output at t = 0, not zero
    np.testing.assert_allclose(run.tau[:, 0], continuous["proposed"].tau[:, 0], rtol=1e-12)


def test_one_sample_of_delay_applies_each_torque_one_period_later(gain):
    """delay_samples 1: the torque computed from y(t_k) is the one held on [t_k+1,
    t_k+2); without its prediction, it is the law at the sample t_k itself."""
    from fjr_drake.laws.discrete import DiscreteLaw, discrete_step, initial_state
    from fjr_drake.sim.diagram import discrete_law

    sc = _sampled(5e-3, delay_samples=1)
    run = simulate(sc, step="python")
    law = discrete_law(sc)
    assert isinstance(law, DiscreteLaw) and law.sampling.predict
    samples = run.samples
    w = initial_state(law, samples["y"][:, 0], samples["reference"][:, 0])
    pending = []
    for k in range(samples["t"].size):
        u, w = discrete_step(law, samples["y"][:, k], samples["reference"][:, k], w)
        np.testing.assert_allclose(u, samples["u"][:, k], rtol=1e-12, atol=1e-12)
        pending.append(w[law_pending(law)])
    # what was computed at t_k is applied from t_k+1
    np.testing.assert_array_equal(np.array(pending[:-1]).T, samples["u"][:, 1:])


def law_pending(law):
    from fjr_drake.laws.discrete import state_layout

    return state_layout(law).pending


def test_the_log_follows_a_faster_control_period():
    """At 2 kHz the logs are taken every 0.5 ms, so every held value is in the log (the
    one at t_end is the last period's: no torque is computed at the end)."""
    run = simulate(_sampled(5e-4))
    np.testing.assert_allclose(np.diff(run.t), 5e-4, rtol=1e-9)
    assert np.all(np.any(np.diff(run.tau[:, :-1], axis=1) != 0.0, axis=0))
    np.testing.assert_array_equal(run.tau[:, -1], run.tau[:, -2])


@pytest.mark.parametrize("period", [0.0, 1e-3])
def test_saturation_is_respected_in_the_log(period):
    limit = np.array([15.0, 10.0])  # below the ~26 N m that holds link 1 against gravity
    run = simulate(_sampled(period, torque_limit=list(limit)))
    assert np.all(np.isfinite(run.tau))
    peak = np.max(np.abs(run.tau), axis=1)
    assert np.all(peak <= limit)
    assert peak[0] == limit[0]  # the limit is active: the test is not vacuous


def test_noise_is_seeded_and_repeatable():
    realism = RealismSpec.realistic_sensors(1.0 / 2000.0)
    runs = [simulate(Scenario(realism=realism, t_end=0.3, seed=seed)).x for seed in (11, 11, 12)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_the_encoder_samples_the_angles_at_the_sample_instants():
    """The measurement the controller reads at t_k is the plant's state at t_k, plus
    row k of the noise table, with the angles on the encoder's grid: the counts a drive
    latches at the sample instant."""
    realism = RealismSpec.realistic_sensors(2e-3)
    sc = Scenario(realism=realism, t_end=0.2, seed=5)
    run = simulate(sc)
    y = run.samples["y"]
    k = np.arange(y.shape[1])
    at = np.searchsorted(run.t, run.samples["t"] - 1e-12)
    np.testing.assert_allclose(run.t[at], run.samples["t"], atol=1e-12)
    noise = noise_table(sc.seed, k.size + 1, realism.noise_std())[k].T
    expected = np.column_stack(
        [quantize_angles(run.x[:, i] + noise[:, n], realism.encoder_resolution)
         for n, i in enumerate(at)]
    )  # fmt: skip
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-15)
    counts = y[:4] / realism.encoder_resolution
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.max(np.abs(y[:4] - run.x[:4, at])) <= realism.encoder_resolution / 2 + 5e-5
