"""The improved law's studies (studies.improved): the period rule's margin, the sampled
L2 bound of the compressed s-loop, and the rows the scripts print."""

from __future__ import annotations

import math

import pytest

from fjr_drake.analysis.targets import SWEEP_TARGETS
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.uncertainty import Uncertainty
from fjr_drake.studies import improved as study
from fjr_drake.studies.sweep.config import SweepConfig, default_block
from fjr_drake.studies.sweep.driver import run_sweep
from fjr_drake.studies.sweep.report import load_sweep, summarize


def test_the_margin_of_the_1khz_design_and_the_papers_law():
    rows = study.margin_rows(
        (("proposed", 0.0), ("improved", 1e-3)), ("final (pi, pi/2)",), bisections=30
    )
    paper, improved = rows
    # the improved law's fastest closed-loop mode is its motor loops, 0.3 / T_d
    assert improved["fastest_mode"] == pytest.approx(300.0, rel=1e-3)
    assert improved["fastest_times_Td"] == pytest.approx(0.3, rel=1e-3)
    assert improved["max_real_part"] < 0 and improved["radius_1ms"] < 1.0
    assert improved["longest_stable_T_ms"] > 2.0  # stable beyond twice its design period
    assert paper["radius_2ms"] > 1.0  # the paper's law is not stable at 500 Hz here


def test_the_compressed_s_loop_keeps_a_sampled_l2_bound():
    rows = {r["design"]: r for r in study.certificate_rows(bisections=25, n_samples=10_000)}
    paper = rows["paper's design (h = 10), law (10)"]
    assert paper["gamma_own_z"] <= paper["certified_gamma"]  # the certificate, sampled
    compressed = next(r for name, r in rows.items() if name.startswith("improved design") and
                      name.endswith("compressed"))  # fmt: skip
    assert math.isfinite(compressed["gamma_paper_z"]) and compressed["gamma_paper_z"] < 10
    assert math.isinf(compressed["gamma_own_z"])  # no bound for its own, heavier z


def test_step_rows_judge_the_step_targets():
    rows = study.step_rows(("improved", "proposed"), ("motor",), workers=1)
    improved, paper = rows
    assert improved["step_targets_met"] and improved["side"] == "motor"
    assert not paper["step_targets_met"] and paper["settle_time"] is None  # never settles
    assert any(f.startswith("settle_time") for f in paper["step_failures"])


def test_ablation_rows_carry_their_variant_and_case():
    rows = study.ablation_rows(("final law",), ("pulse nominal",), workers=1)
    assert [(r["variant"], r["ablation_case"]) for r in rows] == [("final law", "pulse nominal")]
    assert rows[0]["oscillations"] == 0 and len(rows[0]["error_integral"]) == 2


@pytest.mark.slow
@pytest.mark.parametrize("level", sorted(SWEEP_TARGETS))
def test_the_sweep_meets_its_success_target(tmp_path, level):
    """`fjr sweep --controller improved --level L --samples 1000` (seed 0, fused engine):
    the success rate of SWEEP_TARGETS (99.5 % at +-20 %, 90 % at +-50 %); ~25 s each."""
    config = SweepConfig(
        0,
        "improved",
        Scenario(),
        Uncertainty.uniform(level),
        engine="fused",
        block=default_block("fused"),
    )
    db = tmp_path / f"improved_{level:g}.db"
    summary = run_sweep(db, 1000, config, workers=0, progress=False)
    assert summary.ran == 1000 and summary.failed == 0
    _, _, rows = load_sweep(db)
    s = summarize(rows)
    assert s["samples"] == 1000 and s["success_rate"] >= SWEEP_TARGETS[level], s["failure_reasons"]
