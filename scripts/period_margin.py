"""The period rule's margin (issue 12): the linearised closed loop, continuous and sampled.

    python scripts/period_margin.py --out out/period_margin [--quick]

At rest at three poses of the paper's path (the start q = (0, 0), where the s-loop is
fastest, a middle pose and the final pose), nominal plant, the closed loop of plant and
controller (with the improved law's observers) is linearised by central differences of
the compiled functions. Per law and pose: the fastest continuous mode and max |lambda| T_d;
with a zero-order hold of period T on the torque (the observers integrate the held
torque, as in the diagram): the spectral radius of the exact discretisation at T = 1 ms
and 2 ms, and the longest T (bisection) with radius < 1. Then the discrete controller of
a drive (issue 20), linearised as the discrete map it is: per drive mode (speed sensors or
the angle difference, delay, prediction), the largest spectral radius over the poses at
sampling periods of 1 to 2.3 ms, the improved law designed for 1 ms and the paper's law.
Writes OUT/period_margin.json. --quick: the improved 1 kHz design at the final pose.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fjr_drake.studies.improved import MARGIN_POSES, drive_margin_rows, margin_rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/period_margin", help="output directory")
    parser.add_argument("--quick", action="store_true", help="one law, one pose")
    args = parser.parse_args(argv)
    if args.quick:
        rows = margin_rows((("improved", 1e-3),), ("final (pi, pi/2)",), bisections=20)
    else:
        rows = margin_rows(poses=tuple(MARGIN_POSES))
    print(
        "| law | pose | max Re lambda (1/s) | fastest mode (1/s) | x T_d | ZOH radius 1 ms "
        "| 2 ms | stable up to (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        times = "" if r["fastest_times_Td"] is None else f"{r['fastest_times_Td']:.2f}"
        print(
            f"| {r['law']} | {r['pose']} | {r['max_real_part']:.2f} | {r['fastest_mode']:.1f} "
            f"| {times} | {r['radius_1ms']:.3f} | {r['radius_2ms']:.3f} "
            f"| {r['longest_stable_T_ms']:.2f} |"
        )
    if args.quick:
        drive = drive_margin_rows(
            ("the drive (difference, filter, 1 sample of delay)",), (1e-3,),
            ("final (pi, pi/2)",), (("improved", 1e-3),),
        )  # fmt: skip
    else:
        drive = drive_margin_rows()
    periods = [k for k in drive[0] if k.endswith(" ms")]
    print(
        "\n| law (design period) | drive | " + " | ".join(f"radius at {p}" for p in periods) + " |"
    )
    print("|---|---|" + "---|" * len(periods))
    for r in drive:
        design = f" ({r['design_period'] * 1e3:g} ms)" if r["law"] == "improved" else ""
        cells = " | ".join(f"{r[p]:.4f}" for p in periods)
        print(f"| {r['law']}{design} | {r['mode']} | {cells} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "period_margin.json").write_text(json.dumps(rows + drive, indent=2))
    print(f"wrote {out / 'period_margin.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
