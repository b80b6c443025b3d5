"""Figures from saved runs (`runs/*.npz`); plotting never re-simulates.

Fig. 1: angles, nominal; Fig. 2: angular velocities, nominal; Fig. 3:
velocities with the mass +-20 %; Fig. 4: velocities with the stiffness +-20 %
(the paper's figures are missing from its text). Also the tracking
errors and the torques of every case. Each figure shows the paper's law, the
baseline and the improved law (`controller: improved`) where their runs exist.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["CASES", "FIGURE_CONTROLLERS", "STYLES", "load_run", "paper_figures"]

STYLES = {
    "proposed": dict(color="tab:blue", lw=1.4),
    "paper_robust": dict(color="tab:green", lw=1.0, ls=":"),
    "baseline": dict(color="tab:red", lw=1.0, ls="--"),
    "improved": dict(color="tab:purple", lw=1.2, ls="-."),
}
#: The controllers of Figs. 1-4 (III.C as written diverges within 0.1 s: the error and
#: torque grids show it).
FIGURE_CONTROLLERS = ("proposed", "baseline", "improved")


def load_run(path: str | Path) -> dict:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def _runs(runs_dir: Path, case: str, controllers=FIGURE_CONTROLLERS):
    found = {}
    for ctrl in controllers:
        path = runs_dir / f"{ctrl}_{case}.npz"
        if path.exists():
            found[ctrl] = load_run(path)
    return found


def _two_joint_plot(runs_by_case, rows, title, ylabel, path, desired=False):
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    for j, ax in enumerate(axes):
        for case, runs in runs_by_case.items():
            for ctrl, run in runs.items():
                label = f"{ctrl}" + (f" ({case})" if len(runs_by_case) > 1 else "")
                style = dict(STYLES.get(ctrl, {}))
                if len(runs_by_case) > 1 and case.endswith("m20"):
                    style["alpha"] = 0.6
                    style["lw"] = 0.9
                ax.plot(run["t"], run[rows[0]][rows[1] + j], label=label, **style)
        if desired:
            run = next(iter(next(iter(runs_by_case.values())).values()))
            ax.plot(run["t"], run["q_desired"][j], color="k", lw=0.8, alpha=0.5, label="desired")
        ax.set_ylabel(ylabel.format(j=j + 1))
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def paper_figures(runs_dir: str | Path, out: str | Path) -> list[Path]:
    """Write the paper's Figures 1-4 and the error/torque figures; returns their paths."""
    runs_dir, out = Path(runs_dir), Path(out)
    written = []
    nominal = {"nominal": _runs(runs_dir, "nominal")}
    written.append(
        _two_joint_plot(
            nominal, ("x", 0), "Fig. 1: link angles, nominal plant", "q{j} [rad]",
            out / "fig1_angles.png", desired=True,
        )
    )  # fmt: skip
    written.append(
        _two_joint_plot(
            nominal, ("x", 4), "Fig. 2: link angular velocities, nominal plant", "dq{j} [rad/s]",
            out / "fig2_velocities.png",
        )
    )  # fmt: skip
    for name, fig, title in (
        ("mass", "fig3_velocity_mass.png", "Fig. 3: angular velocity, link mass +-20 %"),
        ("stiffness", "fig4_velocity_stiffness.png", "Fig. 4: angular velocity, stiffness +-20 %"),
    ):
        cases = {c: _runs(runs_dir, c) for c in (f"{name}_p20", f"{name}_m20")}
        written.append(_two_joint_plot(cases, ("x", 4), title, "dq{j} [rad/s]", out / fig))
    written.append(_grid_plot(runs_dir, out / "tracking_errors.png", "error"))
    written.append(_grid_plot(runs_dir, out / "torques.png", "tau"))
    return written


CASES = ("nominal", "mass_p20", "mass_m20", "stiffness_p20", "stiffness_m20")


def _grid_plot(runs_dir: Path, path: Path, what: str) -> Path:
    fig, axes = plt.subplots(len(CASES), 2, figsize=(10, 11), sharex=True)
    for i, case in enumerate(CASES):
        runs = _runs(runs_dir, case, ("proposed", "paper_robust", "baseline", "improved"))
        for j in range(2):
            ax = axes[i, j]
            for ctrl, run in runs.items():
                y = run["x"][j] - run["q_desired"][j] if what == "error" else run["tau"][j]
                ax.plot(run["t"], y, label=ctrl, **STYLES.get(ctrl, {}))
            if what == "error":
                ax.set_ylim(-0.3, 0.3)
            ax.set_title(f"{case}, joint {j + 1}", fontsize=9)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    unit = "e = q - q_d [rad]" if what == "error" else "tau [N m]"
    fig.supylabel(unit)
    fig.supxlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
