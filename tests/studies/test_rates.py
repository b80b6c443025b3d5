"""The control-rate study: its rules on hand-made logs, and the command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]


SHORT = 0.5  # s: the horizon of the closed-loop tests here


@pytest.fixture(scope="module")
def continuous():
    return {c: simulate(Scenario(controller=c, t_end=SHORT)) for c in ("proposed", "baseline")}


def test_stability_rule_on_hand_made_logs():
    from fjr_drake.studies.rates import STABLE_ERROR_BOUND, stability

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


def test_the_slowest_rate_is_the_lower_end_of_the_band_that_passes():
    """The band runs from the fastest rate at which every case passes down to the last
    before one fails: a lucky pass below a failing rate does not extend it, and a failing
    fast rate (a law that chatters there) does not hide the band below it."""
    from fjr_drake.studies.rates import passing_band, slowest_rate

    ok, bad = {"stable": True}, {"stable": False}
    results = {
        "a": {"1000": {"x": ok, "y": ok}, "500": {"x": ok, "y": bad}, "200": {"x": ok, "y": ok}},
        "b": {"1000": {"x": bad, "y": ok}, "500": {"x": ok, "y": ok}, "200": {"x": ok}},
        "c": {"1000": {"x": ok}, "500": {"x": ok}, "200": {"x": ok}},
        "d": {"1000": {"x": bad}, "500": {"x": bad}},
    }
    assert passing_band(results, "a") == [1000.0, 1000.0] and slowest_rate(results, "a") == 1000
    assert passing_band(results, "b") == [200.0, 500.0] and slowest_rate(results, "b") == 200
    assert passing_band(results, "c") == [200.0, 1000.0]
    assert passing_band(results, "d") is None and slowest_rate(results, "d") is None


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
    assert set(results) == {"proposed", "baseline", "improved"}
    assert set(results["proposed"]) == {"2000", "1000"}
    # the stiff continuous-time design does not survive 1 kHz; the baseline does, and the
    # improved law, designed for the period, too
    assert results["proposed"]["2000"]["nominal"]["stable"]
    assert not results["proposed"]["1000"]["nominal"]["stable"]
    assert results["baseline"]["1000"]["nominal"]["stable"]
    assert results["improved"]["1000"]["nominal"]["stable"]
    assert summary["slowest_stable_hz"] == {
        "proposed": 2000.0,
        "baseline": 1000.0,
        "improved": 1000.0,
    }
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
    bad = subprocess.run(
        [sys.executable, "-m", "fjr_drake.cli", "rates", "--out", out, "--controllers", "pid"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "--controllers" in bad.stderr


def test_the_plot_is_written_when_no_run_is_stable(tmp_path):
    """Every run diverged (e.g. the paper's law at 1500 and 1000 Hz): no value for a log
    scale, and still a figure (it used to raise "Data cannot be log-scaled")."""
    from fjr_drake.studies.rates import plot_rates

    failed = {"stable": False, "rms_error": None, "torque_variation": None}
    summary = {
        "cases": ["nominal", "mass_p20"],
        "results": {"proposed": {"1500": {"nominal": failed, "mass_p20": failed}}},
    }
    path = plot_rates(summary, tmp_path / "rates.png")
    assert path.stat().st_size > 5_000
