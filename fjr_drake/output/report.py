"""Readable tables of metric rows (pure formatting; no simulation)."""

from __future__ import annotations

import math

__all__ = ["COLUMNS", "fmt", "metrics_markdown"]

COLUMNS = (
    ("rms_error", "RMS err [rad]"),
    ("max_error_motion", "max err motion [rad]"),
    ("peak_error_disturbance", "peak err dist. [rad]"),
    ("final_error", "final err [rad]"),
    ("recovery_time", "recovery [s]"),
    ("oscillations", "osc."),
    ("peak_torque", "peak tau [N m]"),
    ("torque_variation", "tau var. [N m/s]"),
    ("l2_gain", "L2 gain"),
    ("gamma", "gamma"),
)


def fmt(value) -> str:
    """A metric value for a table: 3 significant digits, n/a for missing or non-finite."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if value == 0.0:
        return "0"
    return f"{value:.3g}" if abs(value) >= 1e-3 else f"{value:.2e}"


def metrics_markdown(rows: list[dict]) -> str:
    """Proposed against baseline, case by case, with the targets' verdict."""
    lines = [
        "# The paper's experiment: metrics",
        "",
        "Metrics as defined in docs/paper.md, on a 1 ms log over [0, 4] s. `proposed` is the",
        "combined backstepping H-infinity law (Theorem 1 + the robust terms of III.C);",
        "`paper_robust` is III.C as written; `baseline` is PID + flexible-joint feedforward;",
        "`improved` is the same recursive design with disturbance observers, designed for a",
        "1 kHz controller (docs/improved.md). The L2 gain is sqrt(int |z|^2 / int |w|^2) along",
        "the run, beside the certified gamma (the improved law's compressed s-loop has none).",
        "",
        "| case | controller | " + " | ".join(title for _, title in COLUMNS) + " | targets |",
        "|---|---|" + "---|" * len(COLUMNS) + "---|",
    ]
    for row in rows:
        name = row["controller"]
        if "targets_met" in row:
            verdict = (
                "met" if row["targets_met"] else "MISSED: " + "; ".join(row["target_failures"])
            )
        else:
            verdict = "(not a target)"
        if not row.get("ok", True):
            verdict = f"run failed: {row.get('error', '')}"
        cells = " | ".join(fmt(row.get(key)) for key, _ in COLUMNS)
        lines.append(f"| {row['case']} | {name} | {cells} | {verdict} |")
    failed_robust = [r for r in rows if r["controller"] == "paper_robust" and not r.get("ok")]
    if failed_robust:
        lines += [
            "",
            f"`paper_robust` (III.C exactly as written) diverged in {len(failed_robust)} of "
            f"{sum(r['controller'] == 'paper_robust' for r in rows)} cases. Its torque is the",
            "bounding term -J_max e2/(||e2|| + eps2) rho2 alone, and rho2 has no term that",
            "bounds d/dt u_f2; u_f2 is itself a bounding term that turns with the sign of e1",
            "inside a thin boundary layer, so its derivative is not bounded by any rho2 of the",
            "paper's form and e2 escapes. The bounds used (paper_robust_defaults) were measured",
            "along the nominal run of the combined law; doubling them or thickening the layers",
            "10x did not help.",
        ]
    lines += [
        "",
        "Targets (proposed, improved): nominal: oscillations 0, recovery <= 0.3 s, final error",
        "<= 1e-4 rad, max error in motion <= 1e-3 rad; perturbed: oscillations <= 2, recovery",
        "<= 0.6 s, final error <= 0.01 rad; all: peak torque <= 300 N m.",
        "",
    ]
    return "\n".join(lines)
