"""The paper's claims, on the logged trajectories of the five-case experiment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_drake.analysis.metrics import compute_metrics
from fjr_drake.analysis.targets import NOMINAL_TARGETS, PEAK_TORQUE_LIMIT, PERTURBED_TARGETS
from fjr_drake.output.plotting import load_run
from fjr_drake.scenario.scenario import PAPER_CASES

PERTURBED = [c for c in PAPER_CASES if c != "nominal"]


def _row(paper_runs, label):
    rows, _ = paper_runs
    return rows[label]


def test_every_run_finishes_with_finite_values(paper_runs):
    rows, out = paper_runs
    rows = {k: r for k, r in rows.items() if r["controller"] in ("proposed", "baseline")}
    assert len(rows) == 10
    for label, row in rows.items():
        assert row["ok"], (label, row["error"])
        run = load_run(out / "runs" / f"{label}.npz")
        assert np.all(np.isfinite(run["x"])) and np.all(np.isfinite(run["tau"]))
        assert run["x"].shape == (8, run["t"].size)
        assert run["t"][-1] == pytest.approx(4.0)


def test_logs_reproduce_the_metrics(paper_runs):
    """metrics.json is a pure function of the saved logs."""
    rows, out = paper_runs
    run = load_run(out / "runs" / "proposed_nominal.npz")
    again = compute_metrics(run["t"], run["x"][0:2], run["q_desired"], run["tau"])
    for key, value in again.items():
        assert value == pytest.approx(rows["proposed_nominal"][key], rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("key", sorted(NOMINAL_TARGETS))
def test_proposed_nominal_targets(paper_runs, key):
    row = _row(paper_runs, "proposed_nominal")
    assert row[key] <= NOMINAL_TARGETS[key], (key, row[key])


@pytest.mark.parametrize("case", PERTURBED)
def test_proposed_perturbed_targets(paper_runs, case):
    row = _row(paper_runs, f"proposed_{case}")
    for key, bound in PERTURBED_TARGETS.items():
        assert math.isfinite(row[key]) and row[key] <= bound, (case, key, row[key])


@pytest.mark.parametrize("case", list(PAPER_CASES))
def test_peak_torque(paper_runs, case):
    assert _row(paper_runs, f"proposed_{case}")["peak_torque"] <= PEAK_TORQUE_LIMIT


def test_nominal_empirical_l2_gain_below_certified_gamma(paper_runs):
    row = _row(paper_runs, "proposed_nominal")
    assert math.isfinite(row["l2_gain"]) and row["l2_gain"] > 0.0
    assert row["l2_gain"] <= row["gamma"], (row["l2_gain"], row["gamma"])


@pytest.mark.parametrize("case", PERTURBED)
def test_perturbed_l2_gain_is_reported(paper_runs, case):
    row = _row(paper_runs, f"proposed_{case}")
    assert math.isfinite(row["l2_gain"]) and row["l2_gain"] > 0.0


def test_claim_no_oscillation_where_the_baseline_oscillates(paper_runs):
    """The paper's claim: the proposed law shows no oscillation after the disturbance,
    and converges faster than the model-based dynamic controller."""
    proposed = _row(paper_runs, "proposed_nominal")
    baseline = _row(paper_runs, "baseline_nominal")
    assert proposed["oscillations"] == 0
    assert baseline["oscillations"] > proposed["oscillations"]
    assert proposed["recovery_time"] < baseline["recovery_time"]


def test_nominal_tracking_is_exact_before_the_disturbance(paper_runs):
    """Theorem 1 on the nominal model: started consistent, the error stays ~0 in motion."""
    _, out = paper_runs
    run = load_run(out / "runs" / "proposed_nominal.npz")
    e = run["x"][0:2] - run["q_desired"]
    assert np.max(np.abs(e[:, run["t"] < 2.3])) < 1e-6
