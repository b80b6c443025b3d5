"""`fjr bench` runs and reports every path (a smoke test: no timing is asserted here)."""

from __future__ import annotations

import pytest

pytest.importorskip("casadi")

from fjr_drake.studies import bench


def test_bench_reports_every_path_and_ratio():
    results = bench.run_bench(repeats=1, sweep_samples=0, scipy=False)
    for key in ("casadi_run_s", "fused_run_s", "drake_run_s"):
        assert results[key] > 0.0
        assert results["ratios_to_casadi_interpreted"][key] > 0.0
    # each ratio is that path's median over the interpreted CasADi peer's, in the same rounds
    base = results["runs"]["casadi_run_s"]["median_s"]
    assert base == results["casadi_run_s"] > 0.0
    for key, run in results["runs"].items():
        assert results[key] == run["median_s"]
        assert results["ratios_to_casadi_interpreted"][key] == pytest.approx(run["median_s"] / base)
    assert set(results["targets"]) == {"drake_run_s", "fused_run_s"}
    for key, target in results["targets"].items():
        assert target["ratio"] == results["ratios_to_casadi_interpreted"][key]
        assert target["met"] == (target["ratio"] <= target["target_ratio"])
    assert results["accuracy_met"], results["errors_vs_reference_rad"]
    assert results["fused_counters"]["evals"] > 0
    # the improved law, timed in the same rounds (issue 12)
    table = bench.bench_table(results)
    for key in ("improved_drake_run_s", "improved_fused_run_s"):
        assert results[key] > 0.0 and bench._LABELS[key] in table
    assert set(results["improved_cost"]) == {"drake_run_s", "fused_run_s"}
    assert results["improved_fused_counters"]["evals"] > 0
    assert any(row["error_vs_reference_rad"] <= 1e-6 for row in results["casadi_tolerance_ladder"])
    assert "| target | measured | met |" in bench.bench_table(results)


@pytest.mark.dask
def test_the_sweep_comparison_runs_the_same_samples():
    out = bench.sweep_comparison(3, workers=1)
    assert out["same_samples"] and out["fjr_sweep"]["engine"] == "fused"
    assert out["fjr_sweep"]["samples_per_s"] > 0 and out["casadi"]["samples_per_s"] > 0
    assert out["max_metric_difference"]["rms_error"] < 1e-6
