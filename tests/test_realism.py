"""Deployment realism: sampled-data controller, torque saturation, encoder and noise.

Claims: realism off leaves the paper's diagram as it was; the sampled-data
loop converges to the continuous one as the period goes to zero; the logged
torque is held between samples and respects the limit; the noise is seeded;
the rate study's stability rule and its "slowest rate" do what they say.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fjr_drake.diagram import build_diagram, simulate
from fjr_drake.experiment import evaluate
from fjr_drake.realism import (
    ENCODER_COUNTS,
    RealismSpec,
    noise_table,
    quantize_angles,
    sample_index,
)
from fjr_drake.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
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


# --------------------------------------------------------------------------- #
# The spec
# --------------------------------------------------------------------------- #


def test_realism_is_off_by_default_and_adds_nothing():
    assert not RealismSpec().enabled
    assert not _systems(Scenario()) & REALISM_SYSTEMS
    every = RealismSpec.realistic_sensors(1e-3, torque_limit=[50.0, 50.0])
    assert _systems(Scenario(realism=every)) >= REALISM_SYSTEMS
    # a limit of .inf on both joints is no limit: no Saturation block
    assert "saturation" not in _systems(
        Scenario(realism=RealismSpec(torque_limit=[math.inf, math.inf]))
    )


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("realism:\n  control_period: -1e-3\n", "realism.control_period"),
        ("realism:\n  torque_limit: [10.0]\n", "realism.torque_limit"),
        ("realism:\n  torque_limit: [10.0, -1.0]\n", "realism.torque_limit"),
        ("realism:\n  encoder_resolution: -1.0\n  control_period: 1e-3\n", "encoder_resolution"),
        ("realism:\n  speed_noise_std: .nan\n  control_period: 1e-3\n", "speed_noise_std"),
        ("realism:\n  angle_noise_std: 1e-5\n", "control_period > 0"),
        ("realism:\n  control_period: 5.0\n", "realism.control_period"),
        ("realism:\n  contol_period: 1e-3\n", "contol_period"),
        ("engine: fused\nrealism:\n  control_period: 1e-3\n", "fused"),
    ],
)
def test_bad_realism_values_are_rejected_by_key(tmp_path, text, key):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(key)):
        load_scenario(path)


def test_realism_loads_from_yaml(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        "seed: 7\nrealism:\n  control_period: 2.0e-3\n  torque_limit: [80.0, .inf]\n"
        "  encoder_resolution: 4.79e-5\n  angle_noise_std: 1.0e-5\n  speed_noise_std: 1.0e-3\n"
    )
    sc = load_scenario(path)
    assert sc.seed == 7
    assert sc.realism.control_period == 2e-3
    assert sc.realism.torque_limit == [80.0, math.inf]
    assert sc.realism.enabled and sc.realism.sensors and sc.realism.limited


# --------------------------------------------------------------------------- #
# Pure functions
# --------------------------------------------------------------------------- #


def test_quantize_angles_rounds_the_angles_only():
    res = 0.1
    x = np.array([0.04, 0.06, -0.14, 0.25001, 0.04, 0.06, -0.14, 0.25])
    y = quantize_angles(x, res)
    np.testing.assert_allclose(y[:4], [0.0, 0.1, -0.1, 0.3], atol=1e-15)
    np.testing.assert_array_equal(y[4:], x[4:])
    np.testing.assert_array_equal(quantize_angles(x, 0.0), x)
    assert 2 * np.pi / ENCODER_COUNTS == pytest.approx(4.79e-5, rel=1e-3)


def test_noise_table_is_seeded_and_scaled():
    std = np.repeat([1e-5, 1e-3], 4)
    a, b = noise_table(3, 20000, std), noise_table(3, 20000, std)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, noise_table(4, 20000, std))
    np.testing.assert_allclose(a.std(axis=0), std, rtol=0.03)
    np.testing.assert_allclose(a.mean(axis=0), 0.0, atol=3 * 0.03 * std.max())


def test_sample_index_is_robust_to_event_time_rounding():
    period = 1.0 / 1500.0
    for k in (0, 1, 7, 1499, 5999):
        assert sample_index(k * period, period) == k
        assert sample_index(k * period + 0.5 * period, period) == k
        assert sample_index((k + 1) * period - 1e-3 * period, period) == k


# --------------------------------------------------------------------------- #
# Closed loop
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("controller", ["proposed", "baseline"])
def test_sampled_data_controller_converges_to_the_continuous_one(continuous, controller):
    ref = continuous[controller]
    dev = {}
    for rate in (10_000, 2_000):
        run = simulate(_sampled(1.0 / rate, controller))
        assert run.ok, run.error
        dev[rate] = float(np.max(np.abs(run.q - ref.q)))
    # at 10 kHz the link angles (hence the tracking errors: same q_d) stay within
    # 1e-5 rad of the continuous run (measured: 2e-7 proposed, 4e-6 baseline, over
    # the motion to t = 0.5 s), and the gap shrinks like T (ratio 0.2 here)
    assert dev[10_000] < 1e-5
    assert dev[10_000] < 0.3 * dev[2_000]


def test_hold_keeps_the_torque_constant_between_samples(continuous):
    run = simulate(_sampled(5e-3))  # 200 Hz against the 1 ms log
    changes = np.flatnonzero(np.any(np.diff(run.tau, axis=1) != 0.0, axis=0)) + 1
    # the log at t_k = 5 k ms reads the value held on [t_(k-1), t_k): it changes one
    # log sample later, and only there
    assert changes.size > 0
    assert np.all(changes % 5 == 1)
    # the hold starts from the controller's output at t = 0, not from zero
    np.testing.assert_allclose(run.tau[:, 0], continuous["proposed"].tau[:, 0], rtol=1e-12)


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


def test_random_simulation_of_a_sweep_keeps_the_realism_run():
    """Drake's RandomSimulation (the sweeps) re-randomises the context after the
    factory: the sampled, noisy run must come out the same as `simulate`."""
    from fjr_drake.sweep import SweepConfig, draw_factors, run_sample
    from fjr_drake.uncertainty import Uncertainty

    base = Scenario(realism=RealismSpec.realistic_sensors(1.0 / 2000.0), t_end=0.3)
    config = SweepConfig(0, "proposed", base, Uncertainty.uniform(0.2))
    row = run_sample(config, 3)
    assert row["status"] == "ok", row["error"]
    direct = evaluate(simulate(config.sample_scenario(3, draw_factors(config, 3))))
    assert row["metrics"]["rms_error"] == direct["rms_error"]
    assert row["metrics"]["peak_torque"] == direct["peak_torque"]


# --------------------------------------------------------------------------- #
# The rate study
# --------------------------------------------------------------------------- #


def test_stability_rule_on_hand_made_logs():
    from fjr_drake.rates import STABLE_ERROR_BOUND, stability

    t = np.linspace(0.0, 2.0, 2001)
    q_d = np.zeros((2, t.size))
    tau = np.full((2, t.size), 10.0)
    settled = np.vstack([np.exp(-5 * t), np.zeros_like(t)]) * 0.5
    assert stability(t, settled, q_d, tau, ok=True) == (True, "")
    assert not stability(t, settled, q_d, tau, ok=False, error="diverged")[0]
    growing = np.vstack([1e-3 * np.exp(3 * t), np.zeros_like(t)])  # 0.4 rad at the end
    stable, why = stability(t, growing, q_d, tau, ok=True)
    assert not stable and "error" in why
    cycle = np.vstack([0.5 * STABLE_ERROR_BOUND * np.sin(300 * t), np.zeros_like(t)])
    assert stability(t, cycle, q_d, tau, ok=True)[0]
    assert not stability(t, cycle, q_d, 400.0 * np.sin(300 * t) * np.ones((2, 1)), ok=True)[0]


def test_slowest_rate_needs_every_faster_rate_to_pass():
    from fjr_drake.rates import slowest_rate

    ok, bad = {"stable": True}, {"stable": False}
    results = {
        "a": {"1000": {"x": ok, "y": ok}, "500": {"x": ok, "y": bad}, "200": {"x": ok, "y": ok}},
        "b": {"1000": {"x": bad, "y": ok}, "500": {"x": ok, "y": ok}},
        "c": {"1000": {"x": ok}, "500": {"x": ok}, "200": {"x": ok}},
    }
    assert slowest_rate(results, "a") == 1000.0
    assert slowest_rate(results, "b") is None
    assert slowest_rate(results, "c") == 200.0


def test_fjr_rates_cli(tmp_path):
    base = tmp_path / "short.yaml"
    base.write_text("t_end: 0.3\n")
    out = tmp_path / "rates"
    args = ["--out", out, "--rates", "2000,1000", "--cases", "nominal", "--scenario", base]
    proc = subprocess.run(
        [sys.executable, "-m", "fjr_drake.cli", "rates", *args, "--workers", "1"],
        cwd=ROOT,
        env={**os.environ, "MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "rates.json").read_text())
    results = summary["results"]
    assert set(results) == {"proposed", "baseline"}
    assert set(results["proposed"]) == {"2000", "1000"}
    # the stiff continuous-time design does not survive 1 kHz; the baseline does
    assert results["proposed"]["2000"]["nominal"]["stable"]
    assert not results["proposed"]["1000"]["nominal"]["stable"]
    assert results["baseline"]["1000"]["nominal"]["stable"]
    assert summary["slowest_stable_hz"] == {"proposed": 2000.0, "baseline": 1000.0}
    assert "| proposed | 2000 | 1/1 |" in (out / "rates.md").read_text()
    assert (out / "rates.png").stat().st_size > 10_000
    assert "proposed  slowest stable rate: 2000 Hz" in proc.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "fjr_drake.cli", "rates", "--out", out, "--rates", "fast"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "--rates" in bad.stderr
