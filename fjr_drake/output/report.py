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
    ("torque_variation_ratio", "tau var. / nominal"),
    ("saturated_fraction", "at limit"),
    ("l2_gain", "L2 gain"),
    ("gamma", "gamma"),
    ("in_certified_box", "in box"),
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


def _paper_robust_paragraph(robust: list[dict]) -> list[str]:
    """What the literal III.C law did in these rows, and why it misses what it misses."""
    if not robust:
        return []
    ran = [r for r in robust if r.get("ok", True)]
    missed = sorted({f.split(" ")[0] for r in ran for f in r.get("target_failures", [])})
    lines = [
        "",
        f"`paper_robust` (III.C exactly as written) ran to the end in {len(ran)} of "
        f"{len(robust)} cases.",
    ]
    if len(ran) < len(robust):
        lines.append(
            "Its constants are outside the region where the study of docs/paper_robust.md "
            "found it stable."
        )
    if missed:
        lines += [
            f"It misses these targets: {', '.join(missed)}. Its torque is the bounding term",
            "-J_max e2/(||e2|| + eps2) rho2 alone, and rho2 must dominate d/dt u_f2 along its own",
            "run (docs/paper_robust.md), so k1 and k3 are large: the torque saturates the layer",
            "as soon as ||e2|| > eps2, which sets the peak torque. Inside the layers the law is a",
            "soft proportional loop (the e1 layer is eps1^(1/3) thick), which leaves the nominal",
            "final error and the error in motion above the nominal targets.",
        ]
    return lines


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
        "Every run is also judged on its torque: at its limit at most 1 % of the run, and its",
        "variation at most 100 times the same law's continuous run on the nominal plant",
        "(`tau var. / nominal`; the nominal rows are that run).",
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
    lines += _paper_robust_paragraph([r for r in rows if r["controller"] == "paper_robust"])
    lines += [
        "",
        "What gamma certifies: the L2 gain from w to z of the link-error subsystem (16) under",
        "the fictitious control u_r, with e1 = 0, for states inside the LMI box (docs/paper.md).",
        "It is not the closed loop's gain: there B2 e1 also drives s, and d/dt u_f1 is computed",
        "without the disturbance. The L2 gain column is the ratio along this one run, a lower",
        "bound on the closed loop's gain and nothing more; `fjr l2gain` searches for the worst",
        "disturbance. `in box` says whether the run's states stayed inside the certified box.",
    ]
    lines += [
        "",
        "Targets (proposed, improved): nominal: oscillations 0, recovery <= 0.3 s, final error",
        "<= 1e-4 rad, max error in motion <= 1e-3 rad; perturbed: oscillations <= 2, recovery",
        "<= 0.6 s, final error <= 0.01 rad; all: peak torque <= 300 N m.",
        "",
    ]
    return "\n".join(lines)
