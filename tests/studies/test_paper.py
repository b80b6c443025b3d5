"""The paper's claims, on the logged trajectories of the five-case experiment."""

from __future__ import annotations

import math

import numpy as np
import pytest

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


def test_metrics_json_describes_the_saved_logs(paper_runs):
    """metrics.json and runs/*.npz are the same runs: the metrics recomputed here from
    the saved logs, written out from their definitions (not with the metrics module),
    match the file."""
    rows, out = paper_runs
    for label in ("proposed_nominal", "baseline_mass_p20"):
        run = load_run(out / "runs" / f"{label}.npz")
        e = run["x"][0:2] - run["q_desired"]
        after = run["t"] >= 2.3 - 1e-9
        row = rows[label]
        assert row["rms_error"] == pytest.approx(float(np.sqrt(np.mean(e**2))), rel=1e-9)
        assert row["final_error"] == pytest.approx(float(np.max(np.abs(e[:, -1]))), rel=1e-9)
        assert row["peak_error_disturbance"] == pytest.approx(float(np.abs(e[:, after]).max()))
        assert row["peak_torque"] == pytest.approx(float(np.max(np.abs(run["tau"]))), rel=1e-12)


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


def test_every_row_says_whether_it_stayed_in_the_certified_box(paper_runs):
    """The proposed law's and the baseline's runs stay inside the box the design certifies
    (the motion reaches about half of the speed bounds, the pulse kicks link 2 to 0.5-0.7
    of its 12 rad/s); the perturbed plants are not in the nominal design's ranges, so no
    claim leans on the certificate there."""
    rows, _ = paper_runs
    for label, row in rows.items():
        assert row["plant_certified"] == label.endswith("_nominal"), label
        if row["controller"] in ("proposed", "baseline"):
            assert row["in_certified_box"], (label, row["box_usage"])
            assert 0.3 < row["box_usage"]["dq2"] < 1.0, (label, row["box_usage"])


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
