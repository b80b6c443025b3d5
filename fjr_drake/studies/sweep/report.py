"""Reports of Monte Carlo sweeps: success rate, quantiles, worst samples, plots, the curve.

Everything here reads sweep DBs (`studies.sweep.store.SweepStore`); nothing
simulates. A sample is a *success* when `judge` finds nothing wrong: the run
finished, every metric is finite, and the perturbed-case targets of the
paper's experiment hold. The success rate is given with its 95 % Wilson score
interval, which stays inside [0, 1] and is sound for rates near 0 or 1 and for
small N.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fjr_drake.analysis.metrics import CHATTER_METRICS, METRIC_NAMES
from fjr_drake.analysis.targets import (
    PEAK_TORQUE_LIMIT,
    PERTURBED_TARGETS,
    target_failures,
    targets_for,
)
from fjr_drake.design.tuning import torque_scale
from fjr_drake.output.jsonio import jsonable
from fjr_drake.scenario.uncertainty import FACTORS
from fjr_drake.studies.sweep.config import STATUS_LOST, STATUS_OK, STORED_METRICS
from fjr_drake.studies.sweep.curve import curve_db
from fjr_drake.studies.sweep.store import SweepStore

__all__ = [
    "judge",
    "load_sweep",
    "rate_text",
    "summarize",
    "wilson_interval",
    "write_curve",
    "write_report",
]

#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
#: The metrics plotted: (key, axis label, target bound or None). The final
#: error is the target that the proposed law, without integral action, misses first.
PLOTTED = (
    ("rms_error", "RMS error [rad]", None),
    ("recovery_time", "recovery time [s]", PERTURBED_TARGETS["recovery_time"]),
    ("peak_torque", "peak torque [N m]", PEAK_TORQUE_LIMIT),
    ("final_error", "final error [rad]", PERTURBED_TARGETS["final_error"]),
)
N_WORST = 10
COLORS = {"proposed": "tab:blue", "baseline": "tab:red", "improved": "tab:purple"}


# --------------------------------------------------------------------------- #
# Success rule
# --------------------------------------------------------------------------- #


def judge(row: dict, scale: float = 1.0) -> list[str]:
    """Why a sample is not a success (empty: success); `scale` is the sweep arm's torque
    scale (`design.tuning.torque_scale`, 1 on the paper's arm) for the torque limit.

    Success: the run finished, every metric of the metric table (docs/paper.md) is finite, and
    the perturbed-case targets of the paper's experiment hold
    (`analysis.targets`), for either
    controller.
    """
    if row["status"] != STATUS_OK:
        return [f"run failed: {row['error']}"]
    metrics = {k: (math.nan if v is None else v) for k, v in row["metrics"].items()}
    failures = [
        f"{k} is not finite"
        for k in (*METRIC_NAMES, *CHATTER_METRICS)
        if not (isinstance(metrics.get(k), int | float) and math.isfinite(metrics[k]))
    ]
    for failure in target_failures(metrics, False, scale):
        if failure not in failures:
            failures.append(failure)
    return failures


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (nan, nan for n = 0)."""
    if n <= 0:
        return math.nan, math.nan
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n], got {successes} of {n}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    # Exact ends at 0 and n (the formula gives them only up to round-off).
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def _reason_kind(reason: str) -> str:
    """`final_error = 0.0132 > 0.01` -> `final_error > 0.01`; `run failed: diverged at t = ...`
    -> `run failed: diverged`."""
    if reason.startswith("run failed:"):
        return re.sub(r"\s+at t = .*$", "", reason)[:80]
    return re.sub(r" = \S+", "", reason)


def summarize(rows: list[dict], scale: float = 1.0) -> dict:
    """Success rate, failure reasons, metric quantiles and the worst samples of a sweep
    (`scale` as in `judge`).

    `lost` rows (their Dask worker kept dying: no result) are left out and counted apart."""
    lost = sum(row["status"] == STATUS_LOST for row in rows)
    rows = [row for row in rows if row["status"] != STATUS_LOST]
    judged = [(row, judge(row, scale)) for row in rows]
    n = len(rows)
    ok = sum(row["status"] == STATUS_OK for row in rows)
    successes = sum(not failures for _, failures in judged)
    reasons: dict[str, int] = {}
    for _, failures in judged:
        for kind in dict.fromkeys(_reason_kind(f) for f in failures):
            reasons[kind] = reasons.get(kind, 0) + 1
    quantiles = {}
    for name in STORED_METRICS:
        values = np.array(
            [row["metrics"].get(name, math.nan) for row in rows if row["status"] == STATUS_OK],
            dtype=float,
        )
        values = values[np.isfinite(values)]
        quantiles[name] = {
            "n": int(values.size),
            **{
                f"q{round(100 * q):02d}": (float(np.quantile(values, q)) if values.size else None)
                for q in QUANTILES
            },
        }

    # where the runs went against the box their design is certified on (BOX_FIELDS)
    inside = [row["metrics"].get("in_certified_box") for row in rows if row["status"] == STATUS_OK]
    box = {
        "inside": sum(v is True for v in inside),
        "outside": sum(v is False for v in inside),
        "unknown": sum(not isinstance(v, bool) for v in inside),
    }

    def badness(item):
        row, failures = item
        rms = row["metrics"].get("rms_error", math.nan)
        return (row["status"] == STATUS_OK, -len(failures), -(rms if math.isfinite(rms) else 0.0))

    worst = [
        {**row, "failures": failures} for row, failures in sorted(judged, key=badness)[:N_WORST]
    ]
    lo, hi = wilson_interval(successes, n)
    return {
        "samples": n,
        "lost": lost,
        "ok_runs": ok,
        "failed_runs": n - ok,
        "successes": successes,
        "success_rate": successes / n if n else math.nan,
        "wilson95": [lo, hi],
        "failure_reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        "quantiles": quantiles,
        "certified_box": box,
        "worst": worst,
        "compute_s": float(sum(row["wall_s"] for row in rows)),
    }


def load_sweep(db: str | Path):
    """(config, meta, rows) of the sweep DB at `db`."""
    with SweepStore(db, create=False) as store:
        return store.config(), store.meta(), store.rows()


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, int):
        return str(value)
    return f"{value:.4g}"


def _pct(p: float) -> str:
    return "n/a" if not math.isfinite(p) else f"{100 * p:.1f} %"


def rate_text(summary: dict) -> str:
    """`87.5 % (14/16), 95 % Wilson [64.0 %, 96.5 %]`."""
    lo, hi = summary["wilson95"]
    return (
        f"{_pct(summary['success_rate'])} ({summary['successes']}/{summary['samples']}), "
        f"95 % Wilson [{_pct(lo)}, {_pct(hi)}]"
    )


def summary_markdown(db: Path, config, meta: dict, summary: dict, figures: list[str]) -> str:
    sc = config.scenario
    targets = ", ".join(
        f"{k} <= {v:g}" for k, v in targets_for(nominal=False, scale=arm_scale(config)).items()
    )
    lines = [
        f"# Monte Carlo sweep: {config.controller} controller",
        "",
        f"- DB: `{db}` (created {meta.get('created_utc', '?')}, fjr_drake "
        f"{meta.get('fjr_drake_version', '?')}, Drake {meta.get('drake_version', '?')})",
        f"- samples: {summary['samples']} in the DB (requested {meta.get('samples', '?')}), "
        f"master seed {config.seed}"
        + (
            f"; {summary['lost']} more lost to dying Dask workers (no result, not counted: "
            "re-run the sweep to run them)"
            if summary["lost"]
            else ""
        ),
        f"- uncertainty (true plant; the controller keeps the nominal model): "
        f"{config.uncertainty.describe()}",
        f"- base scenario: t_end = {sc.t_end:g} s, disturbance {sc.disturbance.amplitude:g} N m "
        f"at t = {sc.disturbance.start:g} s, trajectory q0 = {list(sc.trajectory.q0)} -> "
        f"qf = {[round(v, 4) for v in sc.trajectory.qf]} in {sc.trajectory.duration:g} s",
        "",
        "## Success rate",
        "",
        "A sample succeeds when its run finishes, all metrics are finite, and the",
        f"perturbed-case targets of the paper's experiment hold: {targets} (the torque "
        "variation against the controller's continuous run on the nominal plant).",
        "",
        "| samples | runs ok | runs failed | successes | success rate | 95 % Wilson interval |",
        "|---|---|---|---|---|---|",
        f"| {summary['samples']} | {summary['ok_runs']} | {summary['failed_runs']} "
        f"| {summary['successes']} | {_pct(summary['success_rate'])} "
        f"| [{_pct(summary['wilson95'][0])}, {_pct(summary['wilson95'][1])}] |",
        "",
    ]
    if summary["failure_reasons"]:
        lines += ["Why samples miss (a sample may have several reasons):", ""]
        lines += [f"- {kind}: {count}" for kind, count in summary["failure_reasons"].items()]
        lines.append("")
    box = summary.get("certified_box")
    if box:
        lines += [
            f"Finished runs whose states stayed inside the box the design is certified on: "
            f"{box['inside']} of {summary['ok_runs']} ({box['outside']} left it"
            + (f", {box['unknown']} not recorded" if box["unknown"] else "")
            + "); a claim that leans on the certificate holds for those inside only.",
            "",
        ]
    lines += [
        "## Metric quantiles (finished runs)",
        "",
        "| metric | n | min | 5 % | 25 % | median | 75 % | 95 % | max |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, q in summary["quantiles"].items():
        cells = " | ".join(_fmt(q[f"q{round(100 * p):02d}"]) for p in QUANTILES)
        lines.append(f"| {name} | {q['n']} | {cells} |")
    lines += [
        "",
        "## Worst samples",
        "",
        "Failed runs first, then by the number of missed targets, then by RMS error.",
        f"Replay one with `fjr sweep replay --db {db} --sample K --out DIR`.",
        "",
        "| sample | seed | status | why | " + " | ".join(FACTORS) + " | RMS err | recovery | "
        "peak tau |",
        "|---" * (7 + len(FACTORS)) + "|",
    ]
    for row in summary["worst"]:
        factors = row["params"].get("factors", {})
        m = row["metrics"]
        why = "; ".join(row["failures"]) or "success"
        lines.append(
            f"| {row['sample_id']} | {row['seed']} | {row['status']} | {why} | "
            + " | ".join(_fmt(factors.get(f)) for f in FACTORS)
            + f" | {_fmt(m.get('rms_error'))} | {_fmt(m.get('recovery_time'))} "
            f"| {_fmt(m.get('peak_torque'))} |"
        )
    lines += [
        "",
        f"Compute: {summary['compute_s']:.0f} s of simulation in total, "
        f"{summary['compute_s'] / max(summary['samples'], 1):.2f} s per sample.",
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{name}]({name})" for name in figures]
    return "\n".join(lines) + "\n"


def _values(rows, key):
    return np.array([row["metrics"].get(key, math.nan) for row in rows], dtype=float)


def _target(ax, bound, values, vertical: bool, note: bool = True) -> None:
    """The target bound as a dashed line when it is near the data, else as a note."""
    if bound is None:
        return
    top = float(np.max(values)) if values.size else bound
    if bound <= 1.5 * top:
        line = ax.axvline if vertical else ax.axhline
        line(bound, color="k", ls="--", lw=1, label=f"target {bound:g}")
    elif note:
        ax.text(
            0.98,
            0.95,
            f"target <= {bound:g} (off scale)",
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=8,
            color="0.3",
        )


def _plotted(scale: float) -> list[tuple]:
    """PLOTTED with the torque limit scaled to the sweep's arm (`judge`'s `scale`)."""
    return [
        (key, label, bound * scale if key == "peak_torque" else bound)
        for key, label, bound in PLOTTED
    ]


def plot_histograms(rows: list[dict], path: Path, title: str, scale: float = 1.0) -> Path:
    """Histograms of the RMS error, recovery time, peak torque and final error, with the
    target bounds (the torque limit scaled by `scale`, as in `judge`)."""
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(4 * len(PLOTTED), 3.6))
    for ax, (key, label, bound) in zip(axes, _plotted(scale), strict=True):
        values = _values(rows, key)
        values = values[np.isfinite(values)]
        if values.size:
            ax.hist(values, bins=max(5, min(40, int(np.sqrt(values.size)) * 2)), color="0.55")
        _target(ax, bound, values, vertical=True)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        ax.set_xlabel(label)
        ax.set_title(f"{values.size} finite of {len(rows)}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("samples")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_scatter(rows: list[dict], path: Path, title: str, scale: float = 1.0) -> Path:
    """Each plotted metric against each sampled factor; failed runs as ticks on top
    (`scale` as in `judge`)."""
    success = np.array([not judge(row, scale) for row in rows], dtype=bool)
    failed = np.array([row["status"] != STATUS_OK for row in rows], dtype=bool)
    fig, axes = plt.subplots(
        len(PLOTTED), len(FACTORS), figsize=(13, 10), sharex="col", sharey="row", squeeze=False
    )
    for i, (key, label, bound) in enumerate(_plotted(scale)):
        y = _values(rows, key)
        for j, factor in enumerate(FACTORS):
            ax = axes[i, j]
            x = np.array([row["params"].get("factors", {}).get(factor, math.nan) for row in rows])
            ax.scatter(x[success], y[success], s=10, color="tab:green", label="success")
            miss = ~success & ~failed
            ax.scatter(x[miss], y[miss], s=10, color="tab:orange", label="misses a target")
            if failed.any():
                ax.plot(
                    x[failed],
                    np.full(failed.sum(), 0.97),
                    "x",
                    color="tab:red",
                    transform=ax.get_xaxis_transform(),
                    label="run failed",
                )
            _target(ax, bound, y[np.isfinite(y)], vertical=False, note=j == 0)
            ax.grid(alpha=0.3)
            if i == len(PLOTTED) - 1:
                ax.set_xlabel(f"{factor} factor")
            if j == 0:
                ax.set_ylabel(label)
    handles, labels = axes[0, 1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def arm_scale(config) -> float:
    """The torque scale of the sweep's arm (`design.tuning.torque_scale`)."""
    return torque_scale(config.scenario.nominal)


def write_report(db: str | Path, out: str | Path) -> dict:
    """Write summary.md, summary.json, metrics_hist.png and metrics_vs_params.png; return
    the summary."""
    db, out = Path(db), Path(out)
    config, meta, rows = load_sweep(db)
    scale = arm_scale(config)
    summary = summarize(rows, scale)
    rows = [row for row in rows if row["status"] != STATUS_LOST]
    if not rows:
        raise ValueError(f"{db} holds no finished sample yet")
    out.mkdir(parents=True, exist_ok=True)
    title = f"{config.controller}: {config.uncertainty.describe()} (N = {len(rows)})"
    figures = [
        plot_histograms(rows, out / "metrics_hist.png", title, scale).name,
        plot_scatter(rows, out / "metrics_vs_params.png", title, scale).name,
    ]
    (out / "summary.md").write_text(summary_markdown(db, config, meta, summary, figures))
    record = {"db": str(db), "controller": config.controller, "seed": config.seed, **summary}
    (out / "summary.json").write_text(json.dumps(jsonable(record), indent=2))
    return summary


# --------------------------------------------------------------------------- #
# The robustness curve
# --------------------------------------------------------------------------- #


def curve_points(out: str | Path, levels, controllers) -> list[dict]:
    """Success rate and Wilson interval per (controller, level), from the curve's DBs."""
    points = []
    for ctrl in controllers:
        for level in levels:
            config, _, rows = load_sweep(curve_db(out, ctrl, level))
            s = summarize(rows, arm_scale(config))
            points.append(
                {
                    "controller": ctrl,
                    "level": level,
                    "samples": s["samples"],
                    "lost": s["lost"],
                    "successes": s["successes"],
                    "failed_runs": s["failed_runs"],
                    "success_rate": s["success_rate"],
                    "wilson95": s["wilson95"],
                    "failure_reasons": s["failure_reasons"],
                    "final_error_q05_q50_q95": [
                        s["quantiles"]["final_error"][q] for q in ("q05", "q50", "q95")
                    ],
                }
            )
    return points


def write_curve(out: str | Path, levels, controllers) -> list[dict]:
    """robustness_curve.png, curve.json and curve.md under `out`; returns the points."""
    out = Path(out)
    points = curve_points(out, levels, controllers)
    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(12, 4.4))
    for ctrl in controllers:
        pts = [p for p in points if p["controller"] == ctrl]
        x = np.array([100 * p["level"] for p in pts])
        y = np.array([100 * p["success_rate"] for p in pts])
        lo = np.array([100 * p["wilson95"][0] for p in pts])
        hi = np.array([100 * p["wilson95"][1] for p in pts])
        ax.errorbar(
            x,
            y,
            yerr=[np.maximum(y - lo, 0.0), np.maximum(hi - y, 0.0)],
            marker="o",
            capsize=3,
            color=COLORS.get(ctrl),
            label=f"{ctrl} (N = {pts[0]['samples']} per level)",
        )
        q = np.array(
            [[np.nan if v is None else v for v in p["final_error_q05_q50_q95"]] for p in pts],
            dtype=float,
        )
        ax_err.plot(x, q[:, 1], marker="o", color=COLORS.get(ctrl), label=f"{ctrl}: median")
        ax_err.fill_between(
            x, q[:, 0], q[:, 2], color=COLORS.get(ctrl), alpha=0.15, label=f"{ctrl}: 5-95 %"
        )
    for a in (ax, ax_err):
        a.axvline(20, color="0.5", ls=":", lw=1)
        a.set_xlabel("uncertainty level: every factor uniform within +- [%]")
        a.grid(alpha=0.3)
    ax.text(20.5, 3, "paper: +-20 %", color="0.4", fontsize=8)
    ax.set_ylabel("success rate [%] (95 % Wilson interval)")
    ax.set_ylim(-2, 102)
    ax.legend(fontsize=8)
    ax.set_title("Perturbed-case targets met (mass, stiffness, J, B sampled)", fontsize=10)
    ax_err.axhline(PERTURBED_TARGETS["final_error"], color="k", ls="--", lw=1, label="target")
    ax_err.set_ylabel("final error [rad]")
    ax_err.set_yscale("log")  # from the observers' ~1e-9 rad to the offsets of 1e-2 rad
    ax_err.set_title("Final error (log scale; the targets allow 0.01 rad)", fontsize=10)
    ax_err.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "robustness_curve.png", dpi=120)
    plt.close(fig)
    (out / "curve.json").write_text(json.dumps(jsonable(points), indent=2))
    lines = [
        "# Robustness curve",
        "",
        "Every factor (mass, stiffness, motor inertia, damping) uniform within +-level;",
        "success = finished, finite metrics, perturbed-case targets met.",
        "",
        "| controller | level | samples | successes | failed runs | success rate | 95 % Wilson "
        "| misses (samples) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in points:
        lo, hi = p["wilson95"]
        why = ", ".join(f"{k}: {v}" for k, v in p["failure_reasons"].items()) or "none"
        lines.append(
            f"| {p['controller']} | +-{100 * p['level']:g} % | {p['samples']} | {p['successes']} "
            f"| {p['failed_runs']} | {_pct(p['success_rate'])} | [{_pct(lo)}, {_pct(hi)}] "
            f"| {why} |"
        )
    lines += ["", "![robustness curve](robustness_curve.png)"]
    (out / "curve.md").write_text("\n".join(lines) + "\n")
    return points
