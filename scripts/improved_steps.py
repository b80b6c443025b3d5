"""Target 1 of the improved law (issue 12): a constant load, 100 N m on both joints from
2.3 s, on the link side, the motor side and both; nominal plant, continuous loop (fused).

    python scripts/improved_steps.py --out out/steps [--quick]

Per run: `settle_time` (from the step until |q - q_d| <= 1e-3 rad for good; target
<= 0.5 s), the final error, oscillations (target 0), peak error, peak torque (target
<= 300 N m) and torque variation; the paper's law and the baseline for reference.
Writes OUT/steps.json. --quick: the improved law on the link and motor sides only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fjr_drake.output.report import fmt
from fjr_drake.studies.improved import STEP_SIDES, step_rows

COLUMNS = (
    "settle_time",
    "final_error",
    "oscillations",
    "peak_error_disturbance",
    "peak_torque",
    "torque_variation",
)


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
    print(f"wrote {out / 'steps.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
