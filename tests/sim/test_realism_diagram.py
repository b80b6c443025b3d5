"""The realism chain in the closed loop: hold, saturation, encoder, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_drake.laws.backstepping import BacksteppingConstants, backstepping_torque
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.realism import (
    ENCODER_COUNTS,
    RealismSpec,
)
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.diagram import build_diagram
from fjr_drake.sim.simulate import simulate

SHORT = 0.5  # s: the horizon of the closed-loop tests here


REALISM_SYSTEMS = {"sensor_noise", "add_noise", "encoder", "hold", "saturation"}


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
    samples = np.arange(0, run.t.size, 5)
    law, _ = backstepping_torque(
        run.x[:, samples], run.reference[:, samples], ArmParams(), gain, BacksteppingConstants()
    )
    np.testing.assert_allclose(run.tau[:, samples], law, rtol=1e-9, atol=1e-9)
    # the hold starts from the controller's output at t = 0, not from zero
    np.testing.assert_allclose(run.tau[:, 0], continuous["proposed"].tau[:, 0], rtol=1e-12)


def test_the_log_follows_a_faster_control_period():
    """At 2 kHz the logs are taken every 0.5 ms, so every held value is in the log."""
    run = simulate(_sampled(5e-4))
    np.testing.assert_allclose(np.diff(run.t), 5e-4, rtol=1e-9)
    assert np.all(np.any(np.diff(run.tau, axis=1) != 0.0, axis=0))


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


def test_measured_angles_lie_on_the_encoder_grid():
    res = 2 * np.pi / ENCODER_COUNTS
    sc = Scenario(realism=RealismSpec(control_period=1e-3, encoder_resolution=res), t_end=0.2)
    parts = build_diagram(sc)
    context = parts.diagram.CreateDefaultContext()
    encoder = parts.diagram.GetSubsystemByName("encoder")
    y = encoder.get_output_port().Eval(encoder.GetMyContextFromRoot(context))
    counts = y[:4] / res
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    x = parts.plant.GetOutputPort("state").Eval(parts.plant.GetMyContextFromRoot(context))
    assert np.max(np.abs(y[:4] - x[:4])) <= res / 2 + 1e-15
