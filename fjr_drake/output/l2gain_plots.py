"""Figures of the L2-gain study (`studies.l2gain`): they read its summary, never simulate."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fjr_drake.output.plotting import STYLES

__all__ = ["plot_frequency", "plot_pose"]


def plot_frequency(summary: dict, path: str | Path) -> Path:
    """The worst ratio found against the sinusoid's frequency, per controller, with gamma."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for c, r in summary["controllers"].items():
        data = r["ratio_by_frequency_hz"]
        if not data:
            continue
        f = np.array([float(k) for k in data])
        ax.plot(f, list(data.values()), marker="o", label=c, color=STYLES.get(c, {}).get("color"))
        lw = r["linear_worst"]
        if lw is not None and lw["peak_hz"] > 0:
            ax.plot(
                lw["peak_hz"], lw["hinf_norm"], "*", ms=10, color=STYLES.get(c, {}).get("color")
            )
    ax.axhline(summary["gamma"], color="k", ls="--", lw=1, label=f"gamma = {summary['gamma']:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("disturbance frequency [Hz] (sinusoid on one joint, at rest)")
    ax.set_ylabel("sqrt(int |dz|^2 / int |w|^2)")
    ax.set_title("L2 ratio of sinusoids, worst over poses and joints (star: linear peak)")
    return _finish(fig, ax, path)


def _finish(fig, ax, path) -> Path:
    """Grid, legend and layout; the figure saved at `path` and closed."""
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_pose(summary: dict, path: str | Path) -> Path:
    """The linearised loop's H-infinity norm against q2 (poses with q1 = 0), per controller;
    on an arm of n joints (`summary["poses"]`) against the study's numbered poses."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    if summary.get("poses"):
        return _plot_numbered_poses(summary, fig, ax, path)
    for c, r in summary["controllers"].items():
        rows = sorted(
            (row for row in r["linear"] if row["pose"][0] == 0.0), key=lambda x: x["pose"][1]
        )
        if not rows:
            continue
        q2 = [row["pose"][1] for row in rows]
        norm = [row["hinf_norm"] if row["stable"] else math.nan for row in rows]
        ax.plot(q2, norm, marker="o", label=c, color=STYLES.get(c, {}).get("color"))
    ax.axhline(summary["gamma"], color="k", ls="--", lw=1, label=f"gamma = {summary['gamma']:g}")
    ax.set_yscale("log")
    ax.set_xlabel("q2 [rad] (q1 = 0, at rest)")
    ax.set_ylabel("H-infinity norm, w -> z")
    ax.set_title("Linearised closed loop (Drake's Linearize)")
    return _finish(fig, ax, path)


def _plot_numbered_poses(summary: dict, fig, ax, path) -> Path:
    """`plot_pose` on an arm of n joints: the norm at each of the study's poses (1 and 2:
    the motion's start and end), per controller."""
    poses = [tuple(round(v, 6) for v in p) for p in summary["poses"]]
    for c, r in summary["controllers"].items():
        by_pose = {tuple(round(v, 6) for v in row["pose"]): row for row in r["linear"]}
        norm = [
            by_pose[p]["hinf_norm"] if p in by_pose and by_pose[p]["stable"] else math.nan
            for p in poses
        ]
        ax.plot(range(1, len(poses) + 1), norm, marker="o", label=c,
                color=STYLES.get(c, {}).get("color"))  # fmt: skip
    ax.axhline(summary["gamma"], color="k", ls="--", lw=1, label=f"gamma = {summary['gamma']:g}")
    ax.set_yscale("log")
    ax.set_xticks(range(1, len(poses) + 1))
    ax.set_xlabel(f"pose at rest ({len(poses[0])} joints; l2gain.md lists them; 1, 2: start, end)")
    ax.set_ylabel("H-infinity norm, w -> z")
    ax.set_title("Linearised closed loop (central differences of the loop)")
    return _finish(fig, ax, path)
