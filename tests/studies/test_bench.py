"""`fjr bench` runs and reports every path (a smoke test: no timing is asserted here)."""

from __future__ import annotations

import pytest

pytest.importorskip("casadi")

from fjr_drake.studies import bench


def test_bench_reports_every_path_and_ratio():
    results = bench.run_bench(repeats=1, sweep_samples=0, scipy=False)
    runs = results["runs"]
    for key in ("casadi_run_s", "fused_run_s", "drake_run_s"):
        assert results[key] == runs[key]["median_s"] > 0.0
    # each path is matched with the ladder's peer whose error is closest to its own, and
    # its ratio is its median over that peer's, in the same rounds
    ladder = results["casadi_tolerance_ladder"]
    for key, peers in results["matched_peers"].items():
        for mode, peer in peers.items():
            rtol = bench.matching_tolerance(runs[key]["error_vs_reference_rad"], ladder, mode)
            assert peer["rtol"] == peer["atol"] == rtol
            assert peer["key"] == bench.peer_key(mode, rtol, rtol) and runs[peer["key"]]["torque"]
            ratio = results["ratios"][key][f"to_matched_{mode}"]
            assert ratio == pytest.approx(runs[key]["median_s"] / runs[peer["key"]]["median_s"])
        assert results["ratios"][key]["to_tight_interpreted"] == pytest.approx(
            runs[key]["median_s"] / runs["casadi_run_s"]["median_s"]
        )
    target = results["targets"]["fused_run_s"]
    assert target["peer"] == results["matched_peers"]["fused_run_s"]["compiled"]
    assert target["ratio"] == results["ratios"]["fused_run_s"]["to_matched_compiled"]
    assert target["met"] == (target["ratio"] <= 0.5)
    floor = results["pydrake_floor"]
    assert floor["calls"] > floor["empty_calls"] > 0 and floor["floor_s"] > 0.0
    assert results["targets"]["drake_run_s_floor"]["ratio"] == pytest.approx(
        runs["drake_run_s"]["median_s"] / floor["floor_s"]
    )
    assert results["accuracy_met"], results["errors_vs_reference_rad"]
    assert results["fused_counters"]["evals"] > 0
    # the improved law, timed in the same rounds (issue 12)
    table = bench.bench_table(results)
    for key in ("improved_drake_run_s", "improved_fused_run_s"):
        assert results[key] > 0.0 and bench._LABELS[key] in table
    assert set(results["improved_cost"]) == {"drake_run_s", "fused_run_s"}
    assert results["improved_fused_counters"]["evals"] > 0
    assert any(row["error_vs_reference_rad"] <= 1e-6 for row in ladder)
    assert "| target | measured | met |" in table
    assert table.startswith(bench.headline(results)) and "the matching tolerance" in table


def test_the_matching_tolerance_is_the_closest_error_on_a_log_scale():
    ladder = [
        {"mode": "compiled", "rtol": 1e-7, "error_vs_reference_rad": 2.7e-7},
        {"mode": "compiled", "rtol": 1e-8, "error_vs_reference_rad": 7.2e-8},
        {"mode": "compiled", "rtol": 1e-9, "error_vs_reference_rad": 1.5e-8},
        {"mode": "interpreted", "rtol": 1e-6, "error_vs_reference_rad": 3.7e-8},
    ]
    assert bench.matching_tolerance(3.7e-8, ladder, "compiled") == 1e-8  # 0.29 < 0.39 decades
    assert bench.matching_tolerance(2.0e-8, ladder, "compiled") == 1e-9
    assert bench.matching_tolerance(1e-3, ladder, "compiled") == 1e-7
    assert bench.matching_tolerance(1e-3, ladder, "interpreted") == 1e-6
    with pytest.raises(ValueError, match="no nothing rows"):
        bench.matching_tolerance(1e-3, ladder, "nothing")


@pytest.mark.dask
def test_the_sweep_comparison_runs_the_same_samples():
    out = bench.sweep_comparison(3, workers=1, rounds=2)
    assert out["same_samples"] and out["fjr_sweep"]["engine"] == "fused"
    # the target's ratio: the median of each round's own ratio (the peer went first in the
    # second round)
    ours, theirs = out["fjr_sweep"]["samples_per_s_rounds"], out["casadi"]["samples_per_s_rounds"]
    assert out["ratio_rounds"] == [a / b for a, b in zip(ours, theirs, strict=True)]
    assert out["ratio"] == pytest.approx(sum(out["ratio_rounds"]) / 2)
    assert out["fjr_sweep"]["samples_per_s"] > 0 and out["casadi"]["samples_per_s"] > 0
    assert out["max_metric_difference"]["rms_error"] < 1e-6
