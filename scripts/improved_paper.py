"""Target 5 of the improved law and its cost (issue 12): the paper's experiment (five
plants, 100 N m / 10 ms pulse at 2.3 s), the improved law beside the paper's law.

    python scripts/improved_paper.py --out out/paper_improved [--engine auto] [--quick]

Prints the metric table and the cost: peak torque and torque variation, nominal and
worst over the five plants. `--engine auto` is the modular diagram (compiled), as
`fjr paper` runs it. Writes OUT/paper_cases.json. --quick: the nominal plant, fused.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fjr_drake.analysis.metrics import METRIC_NAMES
from fjr_drake.output.report import fmt
from fjr_drake.studies.improved import paper_rows

COLUMNS = METRIC_NAMES


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/paper_improved", help="output directory")
    parser.add_argument("--engine", default="auto", help="auto (modular diagram) or fused")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="nominal plant, fused engine")
    args = parser.parse_args(argv)
    if args.quick:
        rows = paper_rows(cases=("nominal",), engine="fused", workers=1)
    else:
        rows = paper_rows(engine=args.engine, workers=args.workers)
    print("| controller | case | " + " | ".join(COLUMNS) + " | targets |")
    print("|---" * (3 + len(COLUMNS)) + "|")
    for r in rows:
        verdict = "met" if r.get("targets_met") else "; ".join(r.get("target_failures", []))
        cells = " | ".join(fmt(r[c]) for c in COLUMNS)
        print(f"| {r['controller']} | {r['case']} | {cells} | {verdict} |")
    for c in dict.fromkeys(r["controller"] for r in rows):
        rs = [r for r in rows if r["controller"] == c]
        nominal = next(r for r in rs if r["case"] == "nominal")
        print(
            f"{c}: peak torque nominal {nominal['peak_torque']:.4g} N m, worst "
            f"{max(r['peak_torque'] for r in rs):.4g} N m; torque variation nominal "
            f"{nominal['torque_variation']:.4g} N m/s, worst "
            f"{max(r['torque_variation'] for r in rs):.4g} N m/s"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "paper_cases.json").write_text(json.dumps(rows, indent=2))
    print(f"wrote {out / 'paper_cases.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
