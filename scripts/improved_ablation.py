"""Why each piece of the improved law is there (issue 12): the final law against variants
that change one constant of `ImprovedConstants`, continuous loop (fused engine).

    python scripts/improved_ablation.py --out out/ablation [--quick]

Cases: the paper's pulse on the nominal plant, on the +-20 % corner mass x1.2 /
stiffness x0.8, on the +-50 % corners mass x1.5 / stiffness x0.5 and mass x0.5 /
stiffness x1.5 / motor inertia x1.5; a 100 N m step on the link side and on the motor
side (nominal plant). Cells: oscillations / recovery (pulse) or settle time to 1e-3 rad
(step) / peak torque; and int (q - q_d) dt after the nominal pulse. Writes
OUT/ablation.json. --quick: two variants on two cases.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fjr_drake.output.report import fmt
from fjr_drake.studies.improved import ABLATION_CASES, ABLATION_VARIANTS, ablation_rows


def _cell(value) -> str:
    return "never" if value is None else fmt(value)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/ablation", help="output directory")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="two variants, two cases")
    args = parser.parse_args(argv)
    variants, cases = tuple(ABLATION_VARIANTS), tuple(ABLATION_CASES)
    if args.quick:
        variants, cases = variants[:2], ("pulse nominal", "step motor")
    rows = ablation_rows(variants, cases, workers=1 if args.quick else args.workers)
    print("cells: oscillations / recovery (pulse) or settle time (step) [s] / peak torque [N m]")
    print("\n| variant | " + " | ".join(cases) + " |")
    print("|---" * (1 + len(cases)) + "|")
    for v in variants:
        cells = []
        for c in cases:
            r = next(r for r in rows if r["variant"] == v and r["ablation_case"] == c)
            if not r["ok"]:
                cells.append(f"failed: {r['error']}")
                continue
            t = r["settle_time"] if c.startswith("step") else r["recovery_time"]
            cells.append(f"{_cell(r['oscillations'])} / {_cell(t)} / {_cell(r['peak_torque'])}")
        print(f"| {v} | " + " | ".join(cells) + " |")
    if "pulse nominal" in cases:
        print("\nint (q - q_d) dt after the nominal pulse, per joint [rad s]:")
        for v in variants:
            r = next(r for r in rows if r["variant"] == v and r["ablation_case"] == "pulse nominal")
            print(f"  {v}: " + ", ".join(_cell(x) for x in r["error_integral"]))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablation.json").write_text(json.dumps(rows, indent=2))
    print(f"wrote {out / 'ablation.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
