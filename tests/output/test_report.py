"""metrics.md: the table's verdicts and what it says about paper_robust and gamma."""

from __future__ import annotations

from fjr_drake.output.report import metrics_markdown


def _row(controller, ok=True, failures=(), **metrics):
    row = {"case": "nominal", "controller": controller, "ok": ok, **metrics}
    if controller != "baseline":
        row["targets_met"] = ok and not failures
        row["target_failures"] = list(failures)
    if not ok:
        row["error"] = "diverged at t = 0.07 s"
    return row


def test_paper_robust_paragraph_names_the_missed_targets():
    rows = [
        _row("proposed", peak_torque=76.0, in_certified_box=True),
        _row("paper_robust", failures=["peak_torque = 520 > 300"], peak_torque=520.0),
    ]
    text = metrics_markdown(rows)
    assert "ran to the end in 1 of 1 cases" in text
    assert "It misses these targets: peak_torque." in text
    assert "| nominal | paper_robust |" in text and "MISSED: peak_torque = 520 > 300" in text
    # the in-box column is filled from the row
    assert "| yes | met |" in text


def test_a_diverged_paper_robust_run_is_reported_as_such():
    text = metrics_markdown([_row("paper_robust", ok=False)])
    assert "ran to the end in 0 of 1 cases" in text
    assert "run failed: diverged at t = 0.07 s" in text
    assert "misses these targets" not in text


def test_no_paper_robust_rows_no_paragraph_but_always_the_gamma_statement():
    text = metrics_markdown([_row("proposed")])
    assert "paper_robust" not in text.split("| case |")[1]
    assert "What gamma certifies" in text and "e1 = 0" in text
