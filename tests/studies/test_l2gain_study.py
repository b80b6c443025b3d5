"""`fjr l2gain`: the closed loop's gain is searched for, and can exceed gamma."""

from __future__ import annotations

import json
import math

import pytest

from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import DisturbanceSpec, TrajectorySpec
from fjr_drake.sim.diagram import scenario_design
from fjr_drake.studies import l2gain


def _rest(pose):
    return TrajectorySpec(q0=list(pose), qf=list(pose), duration=1.0)


@pytest.mark.parametrize("controller", ["proposed", "baseline"])
def test_the_search_finds_ratios_above_gamma(controller, gain):
    """gamma certifies the subsystem (16) with e1 = 0, not the closed loop: at rest with
    the arm stretched out (q2 = 0), a 1 N m step on joint 2 already gives a ratio above
    gamma (the check can fail: a loop whose gain were below gamma would pass under it)."""
    gamma = scenario_design(Scenario()).gamma
    step = DisturbanceSpec(shape="step", amplitude=1.0, start=0.1, joints=[1])
    row = l2gain.signal_ratio(Scenario(), controller, _rest((0.0, 0.0)), step, gain)
    assert row["ok"]
    assert row["ratio"] > gamma, row["ratio"]


def test_small_amplitudes_approach_the_linear_norm(gain):
    """At 0.1 N m, a step in the linearised loop's worst input direction gives a ratio
    within 5 % of the H-infinity norm of Drake's linearisation (its peak is at DC for the
    proposed law at this pose), and never above it (a ratio is a lower bound)."""
    pose = (0.0, math.pi / 2)
    linear = l2gain._linear(Scenario(), "proposed", pose)
    assert linear["stable"] and linear["peak_hz"] == 0.0
    d = linear["direction"]
    step = DisturbanceSpec(
        shape="step", amplitude=0.1, start=0.1, joints=[0, 1], weights=d["weights"]
    )
    row = l2gain.signal_ratio(Scenario(), "proposed", _rest(pose), step, gain)
    assert row["ratio"] <= linear["hinf_norm"] * (1 + 1e-6)
    assert row["ratio"] == pytest.approx(linear["hinf_norm"], rel=0.05)


def test_the_report_reads_the_summary(tmp_path):
    """The markdown and the plots are written from a summary alone (no simulation)."""
    summary = {
        "gamma": 2.0,
        "certifies": "the subsystem (16)",
        "controllers": {
            "proposed": {
                "worst_ratio": 3.5, "above_gamma": True, "family": "step", "pose": [0.0, 0.0],
                "signal": {"shape": "step", "amplitude": 1.0, "joints": [1], "weights": [],
                           "start": 0.1, "duration": 0.01, "frequency": 0.0},
                "linear_worst": {"hinf_norm": 3.6, "pose": [0.0, 0.0], "peak_hz": 0.0},
                "linear": [{"pose": [0.0, 0.0], "hinf_norm": 3.6, "peak_hz": 0.0, "stable": True}],
                "agreement": None, "runs": 2, "failed_runs": 0,
                "worst_by_family": {"pulse": 1.0, "step": 3.5, "sine": 2.0,
                                    "worst direction": math.nan},
                "ratio_by_frequency_hz": {0.1: 2.0, 10.0: 1.0},
            }
        },
    }  # fmt: skip
    text = l2gain.l2gain_markdown(summary)
    assert "| proposed | 3.5 | step 1 N m, joint 2 | (0, 0) | yes |" in text
    from fjr_drake.output.l2gain_plots import plot_frequency, plot_pose

    assert plot_frequency(summary, tmp_path / "f.png").stat().st_size > 0
    assert plot_pose(summary, tmp_path / "p.png").stat().st_size > 0


@pytest.mark.slow
def test_fjr_l2gain_quick(tmp_path, run_python):
    """The whole command on its small grid (about 80 s on 2 busy cores)."""
    run_python("-m", "fjr_drake.cli", "l2gain", "--quick", "--out", tmp_path)
    data = json.loads((tmp_path / "l2gain.json").read_text())
    assert set(data["controllers"]) == set(l2gain.CONTROLLERS)
    assert data["controllers"]["proposed"]["worst_ratio"] > data["gamma"]


def test_signal_families_cover_the_issue():
    signals = l2gain.signals_at_rest()
    shapes = {s.shape for s in signals}
    assert shapes == {"pulse", "step", "sine"}
    freqs = sorted({s.frequency for s in signals if s.shape == "sine"})
    assert freqs[0] == 0.1 and freqs[-1] == 300.0
    assert {tuple(s.joints) for s in signals} == {(0,), (1,)}
    q2 = sorted({p[1] for p in l2gain.POSES})
    assert q2[0] == pytest.approx(-math.pi) and max(q2) == pytest.approx(math.pi)
