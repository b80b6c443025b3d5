"""Figures from saved runs (`runs/*.npz`); plotting never re-simulates.

Fig. 1: angles, nominal; Fig. 2: angular velocities, nominal; Fig. 3:
velocities with the mass +-20 %; Fig. 4: velocities with the stiffness +-20 %
(the paper's figures are missing from its text). Also the tracking
errors and the torques of every case, `run_figure`, one run's angles, errors
and torques (`fjr run`), and `rates_figure`, the control-rate study (`fjr rates`).
Each figure shows the paper's law, the baseline and the improved law
(`controller: improved`) where their runs exist; a figure whose runs are all missing
is not written.

How they show what matters:

- every panel has a joint loop (`n_joints`, from the log), one panel per joint;
- Figs. 1-4 and `run_figure` have a second column that zooms on the disturbance;
- tracking errors are on a symmetric-log axis, linear within `ERROR_LINTHRESH`
  (errors of 1e-4 to 0.1 rad read side by side), with the 1e-3 rad band of the
  recovery and oscillation metrics drawn;
- torques are scaled per panel; a curve whose peak is more than `OFF_SCALE_RATIO`
  times the next one's is drawn off scale, and the panel says so with its peak;
- the disturbance (where the logged `disturbance` is non-zero) is a shaded band with
  a dotted line at its start, in every panel;
- controllers differ by colour and line style; the +20 % and -20 % runs of Figs. 3-4
  by line style too (`CASE_STYLES`), all opaque; the legend is outside the panels.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

__all__ = [
    "CASES",
    "CASE_STYLES",
    "ERROR_LINTHRESH",
    "FIGURE_CONTROLLERS",
    "OFF_SCALE_RATIO",
    "STYLES",
    "disturbance_windows",
    "load_run",
    "n_joints",
    "off_scale",
    "paper_figures",
    "rates_figure",
    "run_figure",
]

STYLES = {
    "proposed": dict(color="tab:blue", lw=1.4),
    "paper_robust": dict(color="tab:green", lw=1.0, ls=":"),
    "ce": dict(color="tab:orange", lw=1.0, ls=(0, (5, 1, 1, 1))),
    "baseline": dict(color="tab:red", lw=1.0, ls="--"),
    "improved": dict(color="tab:purple", lw=1.2, ls="-."),
}
#: The controllers of Figs. 1-4 (III.C as written diverges within 0.1 s: the error and
#: torque grids show it).
FIGURE_CONTROLLERS = ("proposed", "baseline", "improved")
#: The controllers of the error and torque grids.
GRID_CONTROLLERS = ("proposed", "paper_robust", "baseline", "improved")
CASES = ("nominal", "mass_p20", "mass_m20", "stiffness_p20", "stiffness_m20")
#: Figs. 3-4: the line style of each case (the colour is the controller's).
CASE_STYLES = {"p20": "-", "m20": (0, (4, 1.5))}
#: rad. The error axes are linear within +-1e-4 rad and logarithmic beyond: 1e-4 rad is
#: the finest target (the nominal final error), so an error inside the band counts as
#: exact tracking, and the millirad offsets of the perturbed plants sit a decade above it.
ERROR_LINTHRESH = 1e-4
#: rad, the band of `analysis.metrics.recovery_time` and `oscillations` (DEFAULT_TOL).
RECOVERY_BAND = 1e-3
#: A curve whose peak is more than this times the next largest peak in its panel is
#: drawn off scale (III.C as written peaks at 520-710 N m, the others below 160 N m).
OFF_SCALE_RATIO = 3.0
#: s. The zoom column: from just before the disturbance to 0.45 s after it: the laws' whole
#: recovery (0.15 to 0.25 s) and the baseline's first two periods of ringing.
ZOOM_BEFORE, ZOOM_AFTER = 0.05, 0.45
#: A disturbance present over more than this fraction of the run (a sine, a step from
#: the start) is not shaded and not zoomed on: the band would cover the panel.
MARK_FRACTION = 0.5
#: Joints beyond this are drawn as the norm over the joints in one panel (seven panels
#: of an n-joint arm would not read).
MAX_JOINT_PANELS = 3


def load_run(path: str | Path) -> dict:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def n_joints(run: dict) -> int:
    """The number of joints of a saved run (its state is [q, theta, dq, dtheta])."""
    return run["x"].shape[0] // 4


def disturbance_windows(t: np.ndarray, w: np.ndarray) -> list[tuple[float, float]]:
    """The time intervals over which the logged disturbance `w` (joints x samples) is
    non-zero on any joint, each as (first, last) sample time."""
    active = np.any(np.asarray(w) != 0.0, axis=0)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], active.astype(int), [0]))))
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _marked_windows(run: dict) -> list[tuple[float, float]]:
    """The windows worth shading: none when the disturbance lasts most of the run."""
    t = run["t"]
    windows = disturbance_windows(t, run["disturbance"])
    span = t[-1] - t[0]
    if sum(b - a for a, b in windows) > MARK_FRACTION * span:
        return []
    return windows


def _zoom(run: dict) -> tuple[float, float] | None:
    windows = _marked_windows(run)
    if not windows:
        return None
    start = windows[0][0]
    return max(run["t"][0], start - ZOOM_BEFORE), min(run["t"][-1], start + ZOOM_AFTER)


def _mark_disturbance(ax, windows) -> None:
    for a, b in windows:
        ax.axvspan(a, max(b, a + 1e-3), color="0.55", alpha=0.3, lw=0)
        ax.axvline(a, color="0.35", lw=0.8, ls=":")


def _disturbance_handle() -> matplotlib.patches.Patch:
    from matplotlib.patches import Patch

    return Patch(color="0.55", alpha=0.45, label="disturbance (starts at the dotted line)")


def _band_handle() -> Line2D:
    return Line2D([], [], color="0.6", lw=0.6, ls="--", label="±1e-3 rad (recovery band)")


def _error_axis(ax) -> None:
    ax.set_yscale("symlog", linthresh=ERROR_LINTHRESH, linscale=0.5)
    for sign in (1, -1):
        ax.axhline(sign * RECOVERY_BAND, color="0.6", lw=0.6, ls="--")


def off_scale(peaks: dict[str, float], ratio: float = OFF_SCALE_RATIO) -> tuple[float, list]:
    """(the axis limit, the curves drawn off scale) of a panel whose curves peak at
    `peaks` ({label: max |y|}): the largest peaks are left off while each is more than
    `ratio` times the next; the limit is 1.1 times the largest peak kept (1 when that
    is zero: a flat panel)."""
    order = sorted(peaks, key=peaks.get, reverse=True)
    off = []
    while len(order) > 1 and peaks[order[0]] > ratio * peaks[order[1]]:
        off.append(order.pop(0))
    largest = peaks[order[0]] if order else 0.0
    return (1.1 * largest if largest > 0 else 1.0), off


def _runs(runs_dir: Path, case: str, controllers=FIGURE_CONTROLLERS):
    found = {}
    for ctrl in controllers:
        path = runs_dir / f"{ctrl}_{case}.npz"
        if path.exists():
            found[ctrl] = load_run(path)
    return found


def _joint_signals(run: dict, what: str) -> list[tuple[str, np.ndarray]]:
    """(panel name, signal) per joint of `what` ("q", "q_desired", "dq", "error", "tau",
    "disturbance"), or one norm over the joints beyond MAX_JOINT_PANELS."""
    n = n_joints(run)
    x = run["x"]
    signal = {
        "q": x[0:n],
        "q_desired": run["q_desired"],
        "dq": x[2 * n : 3 * n],
        "error": x[0:n] - run["q_desired"],
        "tau": run["tau"],
        "disturbance": run["disturbance"],
    }[what]
    if n <= MAX_JOINT_PANELS:
        return [(f"joint {j + 1}", signal[j]) for j in range(n)]
    return [(f"norm over the {n} joints", np.linalg.norm(signal, axis=0))]


def _plot(ax, t: np.ndarray, y: np.ndarray, window=None, **style) -> None:
    """`ax.plot(t, y)`, only the samples within `window` (and one beyond each end) when
    the panel is a zoom: a zoom drawn with every sample costs as much as the whole run."""
    if window is not None:
        inside = np.flatnonzero((t >= window[0]) & (t <= window[1]))
        if inside.size:
            keep = slice(max(inside[0] - 1, 0), inside[-1] + 2)
            t, y = t[keep], y[keep]
    ax.plot(t, y, **style)


def _present(runs_by_case: dict, what: str):
    """(the cases that have runs, the first run, its panels of `what`, its zoom window),
    or None when no case has a run (then no figure is written)."""
    runs_by_case = {case: runs for case, runs in runs_by_case.items() if runs}
    if not runs_by_case:
        return None
    first = next(iter(next(iter(runs_by_case.values())).values()))
    return runs_by_case, first, len(_joint_signals(first, what)), _zoom(first)


def _save(fig, path: Path, dpi: int) -> Path:
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _time_figure(
    runs_by_case: dict, what: str, ylabel: str, title: str, path: Path, desired: bool = False
):
    """Rows: the joints; columns: the whole run and the zoom on the disturbance."""
    found = _present(runs_by_case, what)
    if found is None:
        return None
    runs_by_case, first, panels, zoom = found
    cols = 2 if zoom else 1
    fig, axes = plt.subplots(
        panels,
        cols,
        figsize=(11 if zoom else 7.5, 1.2 + 2.4 * panels),
        squeeze=False,
        gridspec_kw={"width_ratios": [3, 2] if zoom else [1]},
    )
    several = len(runs_by_case) > 1
    for case, runs in runs_by_case.items():
        for ctrl, run in runs.items():
            style = dict(STYLES.get(ctrl, {}))
            if several:  # the case by line style, the controller by colour
                style["ls"] = CASE_STYLES.get(case.rsplit("_", 1)[-1], "-")
            for j, (_, y) in enumerate(_joint_signals(run, what)):
                for c, ax in enumerate(axes[j]):
                    _plot(ax, run["t"], y, zoom if c else None, **style)
    for j, (name, _) in enumerate(_joint_signals(first, what)):
        for c, ax in enumerate(axes[j]):
            if desired:
                y = _joint_signals(first, "q_desired")[j][1]
                _plot(ax, first["t"], y, zoom if c else None, color="k", lw=0.8, ls=(0, (1, 1)))
            _mark_disturbance(ax, _marked_windows(first))
            ax.grid(alpha=0.3)
            if c == 1:
                ax.set_xlim(*zoom)
                ax.set_title(f"{name}: zoom on the disturbance", fontsize=9)
                _autoscale_visible(ax)
            else:
                if name.startswith("norm"):  # "dq{j} [rad/s]" -> "|dq| [rad/s]"
                    symbol, _, unit = ylabel.format(name=name, j="").partition(" ")
                    ax.set_ylabel(f"|{symbol}| {unit}")
                else:
                    ax.set_ylabel(ylabel.format(name=name, j=j + 1))
                ax.set_title(name, fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    handles = _controller_handles([c for runs in runs_by_case.values() for c in runs])
    if several:
        handles += [
            Line2D(
                [],
                [],
                color="k",
                ls=CASE_STYLES.get(case.rsplit("_", 1)[-1], "-"),
                label=_case_text(case),
            )
            for case in runs_by_case
        ]
    if desired:
        handles.append(Line2D([], [], color="k", lw=0.8, ls=(0, (1, 1)), label="desired"))
    if _marked_windows(first):
        handles.append(_disturbance_handle())
    _title_and_legend(fig, axes, title, handles, left=0.8, hgap=0.55, wgap=0.7)
    return _save(fig, path, 120)


def _title_and_legend(
    fig,
    axes,
    title: str,
    handles: list,
    left: float = 0.85,
    hgap: float = 0.55,
    wgap: float = 0.75,
) -> None:
    """The title above the panels and the legend below them, outside the data, in margins
    fixed in inches (`left`; `hgap`, `wgap` between the panels): a layout engine would
    cost as much as drawing the figure twice."""
    width, height = fig.get_size_inches()
    rows, cols = axes.shape
    ncol = min(len(handles), 5)
    top, right = 0.6, 0.2
    bottom = 0.6 + 0.2 * -(-len(handles) // ncol)  # tick labels, x label, the legend's rows
    panel_h = (height - top - bottom - (rows - 1) * hgap) / rows
    panel_w = (width - left - right - (cols - 1) * wgap) / cols
    fig.subplots_adjust(
        left=left / width, right=1 - right / width, bottom=bottom / height,
        top=1 - top / height, hspace=hgap / panel_h, wspace=wgap / panel_w,
    )  # fmt: skip
    fig.suptitle(title, y=1 - 0.08 / height, va="top")
    fig.legend(
        handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.02 / height), ncol=ncol,
        fontsize=8, frameon=False,
    )  # fmt: skip


def _case_text(case: str) -> str:
    name, _, level = case.rpartition("_")
    if level in ("p20", "m20"):
        return f"{name} {'+' if level == 'p20' else '-'}20 %"
    return case


def _controller_handles(controllers) -> list[Line2D]:
    return [
        Line2D([], [], label=ctrl, **STYLES.get(ctrl, {})) for ctrl in dict.fromkeys(controllers)
    ]


def _autoscale_visible(ax) -> None:
    """Scale the y-axis to the curves within the x-limits (matplotlib scales to all)."""
    lo, hi = ax.get_xlim()
    values = []
    for line in ax.get_lines():
        x, y = (np.asarray(v, dtype=float) for v in line.get_data())
        if x.size > 2:  # not the axhline/axvline marks
            inside = (x >= lo) & (x <= hi)
            values.append(y[inside & np.isfinite(y)])
    values = np.concatenate(values) if values else np.array([])
    if values.size:
        low, high = values.min(), values.max()
        pad = 0.06 * (high - low) if high > low else (0.1 * abs(high) or 1.0)
        ax.set_ylim(low - pad, high + pad)


def paper_figures(runs_dir: str | Path, out: str | Path) -> list[Path]:
    """Write the paper's Figures 1-4 and the error/torque figures whose runs are in
    `runs_dir`; returns the paths written."""
    runs_dir, out = Path(runs_dir), Path(out)
    nominal = {"nominal": _runs(runs_dir, "nominal")}
    figures = [
        _time_figure(
            nominal,
            "q",
            "q{j} [rad]",
            "Fig. 1: link angles, nominal plant",
            out / "fig1_angles.png",
            desired=True,
        ),
        _time_figure(
            nominal,
            "dq",
            "dq{j} [rad/s]",
            "Fig. 2: link angular velocities, nominal plant",
            out / "fig2_velocities.png",
        ),
    ]
    for name, fig, title in (
        ("mass", "fig3_velocity_mass.png", "Fig. 3: link angular velocities, link mass +-20 %"),
        (
            "stiffness",
            "fig4_velocity_stiffness.png",
            "Fig. 4: link angular velocities, joint stiffness +-20 %",
        ),
    ):
        cases = {c: _runs(runs_dir, c) for c in (f"{name}_p20", f"{name}_m20")}
        figures.append(_time_figure(cases, "dq", "dq{j} [rad/s]", title, out / fig))
    figures.append(_grid_figure(runs_dir, out / "tracking_errors.png", "error"))
    figures.append(_grid_figure(runs_dir, out / "torques.png", "tau"))
    return [path for path in figures if path is not None]


def _peak(t: np.ndarray, y: np.ndarray, window=None) -> float:
    inside = np.ones(t.size, bool) if window is None else (t >= window[0]) & (t <= window[1])
    values = np.abs(y[inside])
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else np.nan


def _grid_figure(runs_dir: Path, path: Path, what: str):
    """Rows: the cases with runs; columns: each joint, and beside it the zoom on the
    disturbance; every grid controller's run."""
    found = _present({case: _runs(runs_dir, case, GRID_CONTROLLERS) for case in CASES}, what)
    if found is None:
        return None
    runs_by_case, first, panels, zoom = found
    per_joint = 2 if zoom else 1
    fig, axes = plt.subplots(
        len(runs_by_case),
        panels * per_joint,
        # at least 9 in wide: one panel pair (the norm over n joints) holds the legend's row
        figsize=(max(9.0, (7.0 if zoom else 5.0) * panels), 1.4 + 2.0 * len(runs_by_case)),
        sharex="col",
        squeeze=False,
        gridspec_kw={"width_ratios": [3, 2] * panels if zoom else [1] * panels},
    )
    windows = _marked_windows(first)
    for i, (case, runs) in enumerate(runs_by_case.items()):
        for j in range(panels):
            pair = list(axes[i, j * per_joint : (j + 1) * per_joint])
            peaks: list[dict] = [{} for _ in pair]
            for ctrl, run in runs.items():
                name, y = _joint_signals(run, what)[j]
                for k, ax in enumerate(pair):
                    _plot(ax, run["t"], y, zoom if k else None, **STYLES.get(ctrl, {}))
                    peaks[k][ctrl] = _peak(run["t"], y, zoom if k else None)
            for k, ax in enumerate(pair):
                _mark_disturbance(ax, windows)
                if what == "error":
                    _error_axis(ax)
                else:
                    _torque_limits(
                        ax,
                        {c: p for c, p in peaks[k].items() if np.isfinite(p)},
                        norm=name.startswith("norm"),
                    )
                ax.grid(alpha=0.3)
            pair[0].set_title(f"{_case_text(case)}, {name}", fontsize=9)
            if zoom:
                pair[1].set_xlim(*zoom)
                # one pair (the norm over n joints): the row's title names it already
                zoom_title = "zoom on the disturbance" if panels == 1 else f"{name}: zoom"
                pair[1].set_title(zoom_title, fontsize=9)
    handles = _controller_handles([c for runs in runs_by_case.values() for c in runs])
    if what == "error":
        handles.append(_band_handle())
        fig.supylabel(f"e = q - q_d [rad] (symmetric log, linear within ±{ERROR_LINTHRESH:g})")
        title = "Tracking errors, every case"
    else:
        fig.supylabel("tau [N m]")
        title = "Motor torques, every case"
    if windows:
        handles.append(_disturbance_handle())
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    _title_and_legend(fig, axes, title, handles, left=1.05, hgap=0.4, wgap=0.75)
    return _save(fig, path, 110)


def _torque_limits(ax, peaks: dict[str, float], norm: bool = False) -> None:
    """The panel's scale from its curves, the outliers off scale and said so; a norm over
    the joints (`norm`) is never negative: from 0."""
    if not peaks:
        return
    limit, off = off_scale(peaks)
    ax.set_ylim(0.0 if norm else -limit, limit)
    if off:
        text = "; ".join(f"{c} off scale (peak {peaks[c]:.0f} N m)" for c in off)
        ax.text(
            0.99,
            0.04,
            text,
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=7,
            color=STYLES.get(off[0], {}).get("color", "k"),
            bbox=dict(facecolor="white", alpha=0.8, lw=0),
        )


def run_figure(npz: str | Path, path: str | Path, title: str = "") -> Path:
    """One run (`fjr run`): link angles with the desired ones, tracking errors
    (symmetric log) and motor torques, joint by joint, the disturbance shaded; beside
    them the disturbance itself, the errors and the torques zoomed on it."""
    run = load_run(npz)
    zoom = _zoom(run)
    left = (("q", "link angle [rad]"), ("error", "error q - q_d [rad]"), ("tau", "torque [N m]"))
    right = (("disturbance", "disturbance [N m]"), *left[1:])
    cols = 2 if zoom else 1
    fig, axes = plt.subplots(
        len(left),
        cols,
        figsize=(11 if zoom else 7.5, 8.5),
        squeeze=False,
        sharex="col",
        gridspec_kw={"width_ratios": [3, 2] if zoom else [1]},
    )
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    lines = ("-", "--", "-.", ":")
    desired = _joint_signals(run, "q_desired")
    windows = _marked_windows(run)
    handles = []
    for c, rows in enumerate((left, right)[:cols]):
        for r, (what, ylabel) in enumerate(rows):
            ax = axes[r, c]
            for j, (name, y) in enumerate(_joint_signals(run, what)):
                style = dict(color=colours[j % len(colours)], ls=lines[j % len(lines)], lw=1.2)
                window = zoom if c else None
                _plot(ax, run["t"], y, window, **style)
                if what == "q":
                    _plot(ax, run["t"], desired[j][1], window, color="k", lw=0.8, ls=(0, (1, 1)))
                    handles.append(Line2D([], [], label=name, **style))
            _mark_disturbance(ax, windows)
            if what == "error":
                _error_axis(ax)
            ax.grid(alpha=0.3)
            ax.set_ylabel(ylabel)
            if c == 1:
                ax.set_xlim(*zoom)
                if what != "error":
                    _autoscale_visible(ax)
    if zoom:
        axes[0, 1].set_title("zoom on the disturbance", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    handles.append(Line2D([], [], color="k", lw=0.8, ls=(0, (1, 1)), label="desired"))
    handles.append(_band_handle())
    if windows:
        handles.append(_disturbance_handle())
    _title_and_legend(fig, axes, title or Path(npz).stem, handles, left=0.85, hgap=0.2, wgap=1.05)
    return _save(fig, Path(path), 110)


#: The plants of the rate study by marker (the controller is the colour and line style).
CASE_MARKERS = dict(zip(CASES, "osv^D", strict=True))


def rates_figure(summary: dict, path: str | Path) -> Path:
    """The control-rate study (`studies.rates.run_rates`'s summary): RMS tracking error
    and torque variation against the rate, per controller (colour and line style) and
    plant (marker), the rates of the study as the ticks; below each panel a strip with
    a cross, in the controller's row, at each rate where plants are unstable, and
    their count (an unstable run has no value above)."""
    rates_axis = sorted({float(r) for by_rate in summary["results"].values() for r in by_rate})
    n_cases = len(summary["cases"])
    controllers = list(summary["results"])
    fig, axes = plt.subplots(
        2,
        2,
        figsize=(11, 5.6),
        sharex="col",
        gridspec_kw={"height_ratios": [5, 0.6 + 0.35 * len(controllers)]},
    )
    panels = (
        ("rms_error", "RMS tracking error [rad]"),
        ("torque_variation", "torque variation [N m/s]"),
    )
    for col, (key, ylabel) in enumerate(panels):
        ax, strip = axes[0, col], axes[1, col]
        for c, (controller, by_rate) in enumerate(summary["results"].items()):
            style = {**STYLES.get(controller, {}), "ms": 4.5}
            rates = [float(r) for r in by_rate]
            for case in summary["cases"]:
                values = [
                    runs[case][key] if runs[case]["stable"] else np.nan for runs in by_rate.values()
                ]
                values = [np.nan if v is None else v for v in values]
                ax.plot(rates, values, marker=CASE_MARKERS.get(case, "o"), **style)
            for rate, runs in by_rate.items():
                bad = sum(not run["stable"] for run in runs.values())
                if bad:
                    strip.plot(float(rate), c, "x", color=style.get("color"), ms=7, mew=1.5)
                    strip.annotate(
                        f"{bad}/{n_cases}",
                        (float(rate), c),
                        xytext=(5, -3),
                        textcoords="offset points",
                        fontsize=7,
                        color=style.get("color"),
                    )
        # a log scale needs a positive value: a study in which no run is stable has none
        if any(np.isfinite(v) and v > 0 for line in ax.get_lines() for v in line.get_ydata()):
            ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
        else:
            ax.text(0.5, 0.5, "no stable run", transform=ax.transAxes, ha="center")
            ax.grid(alpha=0.3)
        ax.set_ylabel(ylabel)
        strip.set_ylim(len(controllers) - 0.5, -0.5)
        strip.set_yticks(range(len(controllers)), controllers, fontsize=7)
        strip.set_ylabel("unstable", fontsize=8)
        strip.grid(alpha=0.3, axis="x")
        strip.set_xscale("log")
        strip.set_xticks(rates_axis, [f"{r:g}" for r in rates_axis])
        strip.minorticks_off()
        low, high = rates_axis[0], rates_axis[-1]
        strip.set_xlim(low / (1.25 if high > low else 2), high * (1.25 if high > low else 2))
        plt.setp(strip.get_xticklabels(), rotation=45 if len(rates_axis) > 5 else 0)
        strip.set_xlabel("control rate [Hz]")
    handles = _controller_handles(controllers) + [
        Line2D(
            [],
            [],
            color="0.3",
            ls="none",
            marker=CASE_MARKERS.get(case, "o"),
            label=_case_text(case),
        )
        for case in summary["cases"]
    ]
    title = "Control rates: sampled-data controllers with realistic sensors, every plant"
    bottom_gap = 0.75 if len(rates_axis) > 5 else 0.55  # rotated rate labels
    _title_and_legend(fig, axes, title, handles, left=1.05, hgap=0.15, wgap=0.9)
    fig.subplots_adjust(bottom=fig.subplotpars.bottom + (bottom_gap - 0.55) / 5.6)
    return _save(fig, Path(path), 120)
