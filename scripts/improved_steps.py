"""Target 1 of the improved law (issue 12): a constant load, 100 N m on both joints from
2.3 s, on the link side, the motor side and both; nominal plant, continuous loop (fused).

    python scripts/improved_steps.py --out out/steps [--quick]

Per run: `settle_time` (from the step until |q - q_d| <= 1e-3 rad for good; target
<= 0.5 s), the final error, oscillations (target 0), peak error, peak torque (target
<= 300 N m) and torque variation; the paper's law and the baseline for reference.
Writes OUT/steps.json and OUT/steps.png (|q - q_d| after the step, each side and
controller, from the same runs repeated in this process). --quick: the improved law on
the link and motor sides only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from fjr_drake.output.plotting import STYLES
from fjr_drake.output.report import fmt
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import DisturbanceSpec
from fjr_drake.sim.simulate import simulate
from fjr_drake.studies.improved import STEP_SIDES, step_rows

COLUMNS = (
    "settle_time",
    "final_error",
    "oscillations",
    "peak_error_disturbance",
    "peak_torque",
    "torque_variation",
)


def plot(rows, path: Path) -> Path:
    """max_j |q_j - q_d,j| (log scale) after the step, one panel per side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sides = list(dict.fromkeys(r["side"] for r in rows))
    fig, axes = plt.subplots(1, len(sides), figsize=(4.2 * len(sides), 3.6), sharey=True)
    for ax, side in zip(np.atleast_1d(axes), sides, strict=True):
        for r in rows:
            if r["side"] != side:
                continue
            sc = Scenario(
                controller=r["controller"],
                engine="fused",
                disturbance=DisturbanceSpec(shape="step", side=side),
            )
            run = simulate(sc)
            e = np.max(np.abs(run.q - run.q_desired), axis=0)
            after = run.t >= sc.disturbance.start - 0.05
            style = STYLES.get(r["controller"], {})
            ax.semilogy(run.t[after], np.maximum(e[after], 1e-12), label=r["controller"], **style)
        ax.axhline(1e-3, color="k", lw=0.8, ls=":")
        ax.axvline(2.3 + 0.5, color="0.5", lw=0.8, ls=":")
        where = "both sides" if side == "both" else f"{side} side"
        ax.set_title(f"100 N m step from 2.3 s, {where}", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3, which="both")
    np.atleast_1d(axes)[0].set_ylabel("max_j |q_j - q_d,j| [rad]")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/steps", help="output directory")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="improved law, two sides")
    args = parser.parse_args(argv)
    if args.quick:
        rows = step_rows(("improved",), ("link", "motor"), workers=1)
    else:
        rows = step_rows(sides=STEP_SIDES, workers=args.workers)
    print("| controller | side | " + " | ".join(COLUMNS) + " | targets |")
    print("|---" * (3 + len(COLUMNS)) + "|")
    for r in rows:
        verdict = "met" if r["step_targets_met"] else "missed: " + "; ".join(r["step_failures"])
        cells = " | ".join(fmt(r[c]) if r[c] is not None else "never" for c in COLUMNS)
        print(f"| {r['controller']} | {r['side']} | {cells} | {verdict} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "steps.json").write_text(json.dumps(rows, indent=2))
    print(f"wrote {out / 'steps.json'}, {plot(rows, out / 'steps.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
