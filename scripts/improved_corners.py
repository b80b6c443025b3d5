"""Target 2 of the improved law (issue 12): the 16 corners of +-20 % on mass, stiffness,
motor inertia and damping, the paper's scenario (100 N m, 10 ms pulse at 2.3 s),
continuous loop (fused engine).

    python scripts/improved_corners.py --out out/corners [--level 0.2] [--quick]

One row per corner and controller (the improved law, and the paper's law for reference);
targets: final error <= 1e-3 rad, <= 2 oscillations, recovery <= 0.3 s. Writes
OUT/corners_LEVEL.json. --quick: two corners, the improved law only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fjr_drake.output.report import fmt
from fjr_drake.studies.improved import corner_rows

COLUMNS = (
    "final_error",
    "oscillations",
    "recovery_time",
    "peak_error_disturbance",
    "peak_torque",
    "torque_variation",
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/corners", help="output directory")
    parser.add_argument("--level", type=float, default=0.2)
    parser.add_argument("--controllers", default="improved,proposed")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="two corners, improved law")
    args = parser.parse_args(argv)
    controllers = tuple(c for c in args.controllers.split(",") if c)
    if args.quick:
        lo, hi = 1 - args.level, 1 + args.level
        rows = corner_rows(
            args.level, ("improved",), workers=1, corners=[(hi, lo, hi, lo), (lo, hi, lo, hi)]
        )
    else:
        rows = corner_rows(args.level, controllers, workers=args.workers)
    print("| controller | mass | stiff. | J | B | " + " | ".join(COLUMNS) + " | met |")
    print("|---" * (6 + len(COLUMNS)) + "|")
    for r in rows:
        factors = " | ".join(f"{f:g}" for f in r["plant"])
        cells = " | ".join(fmt(r[c]) for c in COLUMNS)
        print(f"| {r['controller']} | {factors} | {cells} | {r['corner_targets_met']} |")
    for c in dict.fromkeys(r["controller"] for r in rows):
        rs = [r for r in rows if r["controller"] == c]
        print(
            f"{c}: {sum(r['corner_targets_met'] for r in rs)}/{len(rs)} corners meet the "
            f"targets; worst final error {max(r['final_error'] for r in rs):.3g} rad, worst "
            f"recovery {max(r['recovery_time'] for r in rs):.3g} s, max oscillations "
            f"{max(r['oscillations'] for r in rs)}, max peak torque "
            f"{max(r['peak_torque'] for r in rs):.4g} N m"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"corners_{args.level:g}.json"
    path.write_text(json.dumps(rows, indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
