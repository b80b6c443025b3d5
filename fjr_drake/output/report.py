"""Readable tables of metric rows (pure formatting; no simulation)."""

from __future__ import annotations

import math

from fjr_drake.analysis.targets import exceeds

__all__ = [
    "COLUMNS",
    "CONTROLLER_TEXT",
    "METRIC_TEXT",
    "fmt",
    "metrics_markdown",
    "run_summary",
    "why",
]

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


#: Each metric in words and its unit (`fjr run`'s summary; `analysis.metrics` defines them).
METRIC_TEXT = {
    "rms_error": ("RMS tracking error", "rad"),
    "max_error_motion": ("max error during the motion", "rad"),
    "peak_error_disturbance": ("peak error after the disturbance", "rad"),
    "final_error": ("final error", "rad"),
    "recovery_time": ("recovery to within 1e-3 rad", "s"),
    "oscillations": ("oscillations beyond 1e-3 rad", ""),
    "peak_torque": ("peak torque", "N m"),
    "torque_variation": ("torque variation", "N m/s"),
}

#: What each controller is, for the tables' text (only the rows' controllers are described).
CONTROLLER_TEXT = {
    "proposed": "`proposed` is the combined backstepping H-infinity law (Theorem 1 + the "
    "robust terms of III.C);",
    "ce": "`ce` is Theorem 1 alone (certainty equivalence, no robust terms);",
    "paper_robust": "`paper_robust` is III.C as written;",
    "baseline": "`baseline` is PID + flexible-joint feedforward;",
    "improved": "`improved` is the same recursive design with disturbance observers, "
    "designed for a 1 kHz controller (docs/improved.md);",
}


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


def metrics_markdown(
    rows: list[dict], left_out: dict[str, str] | None = None, torque_limit: float = 300.0
) -> str:
    """The rows case by case, with the targets' verdict; the text describes the rows'
    controllers only, and `left_out` ({controller: why}) says why others are absent."""
    present = list(dict.fromkeys(row["controller"] for row in rows))
    described = " ".join(CONTROLLER_TEXT.get(c, f"`{c}`;") for c in present).rstrip(";")
    lines = [
        "# The paper's experiment: metrics",
        "",
        f"Metrics as defined in docs/paper.md, on each run's uniform log. {described}.",
        "The L2 gain is sqrt(int |z|^2 / int |w|^2) along the run, beside the certified gamma"
        + (" (the improved law's compressed s-loop has none)." if "improved" in present else "."),
    ]
    for controller, reason in (left_out or {}).items():
        lines.append(f"`{controller}` is not in the table: {reason}.")
    lines += [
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
            verdict += why(row)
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
        f"Targets ({', '.join(c for c in present if c != 'baseline')}): nominal: "
        "oscillations 0, recovery <= 0.3 s, final error",
        "<= 1e-4 rad, max error in motion <= 1e-3 rad; perturbed: oscillations <= 2, recovery",
        f"<= 0.6 s, final error <= 0.01 rad; all: peak torque <= {torque_limit:.4g} N m"
        + (" (300 N m on the paper's arm, scaled to this one)." if torque_limit != 300.0 else "."),
        "",
    ]
    return "\n".join(lines)


def why(row: dict) -> str:
    """The measured reason of a row's missed targets (`analysis.evaluate.miss_reason`)
    as the verdict's tail, `" (why: ...)"`, or "" when it has none."""
    reason = row.get("miss_reason")
    return f" (why: {reason})" if reason else ""


def run_summary(row: dict, targets: dict[str, float], judged: bool = True) -> str:
    """One run's metrics as a table with units and each target (`fjr run`), and the
    verdict on the last line.

    `row` is `analysis.evaluate`'s; `targets` the bounds it is judged by (metric ->
    upper bound: `analysis.targets.targets_for` its plant); `judged`: whether they are
    the controller's own targets (the paper sets none for the baseline: its verdict is
    then given as a comparison). A metric that is not finite (a run that ends before
    the disturbance has none after it) is "not judged", never "met"."""
    lines = [f"  {'metric':36s} {'value':>10s}  {'unit':6s} target"]
    missed, unjudged = [], []
    for key, (text, unit) in METRIC_TEXT.items():
        value = row.get(key)
        finite = isinstance(value, int | float) and math.isfinite(value)
        target = ""
        if key in targets:
            bound = targets[key]
            if not finite:
                target = f"<= {bound:g}: not judged"
                unjudged.append(key)
            elif exceeds(value, bound):
                target = f"<= {bound:g}: MISSED"
                missed.append(f"{key} = {value:.4g} > {bound:g}")
            else:
                target = f"<= {bound:g}: met"
        lines.append(f"  {text:36s} {fmt(value):>10s}  {unit:6s} {target}".rstrip())
    gamma = row.get("gamma")
    if isinstance(gamma, float) and math.isfinite(gamma):
        lines.append(
            f"  {'L2 gain along the run (a lower bound)':36s} {fmt(row.get('l2_gain')):>10s}"
            f"  {'':6s} certified gamma {gamma:g} (the link subsystem, e1 = 0)"
        )
    if "in_certified_box" in row:
        lines.append(f"  {'stayed in the certified box':36s} {fmt(row['in_certified_box']):>10s}")
    if not row.get("ok", True):
        verdict = f"the run FAILED: {row.get('error', '')}"
    else:
        parts = ["MISSED: " + "; ".join(missed)] if missed else []
        if missed:
            parts[0] += why(row)
        if unjudged:
            parts.append(
                ("" if missed else "met where judged; ")
                + f"not judged (no finite value): {', '.join(unjudged)}"
            )
        verdict = "; ".join(parts) if parts else "met"
        verdict = (
            f"targets {verdict}"
            if judged
            else f"no targets of its own (the paper's are for its law); by them: {verdict}"
        )
    lines.append(f"verdict: {verdict}")
    return "\n".join(lines)
