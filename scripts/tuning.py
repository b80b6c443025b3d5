"""Reproduce the constants of the paper's law from their stated rules (docs/tuning.md).

    python scripts/tuning.py --out DIR [--quick] [--scenario FILE]

Prints each rule's result and writes DIR/tuning.json with the record (every
candidate tried). --quick checks the rules' arithmetic on the paper arm without
the Lambda search (which simulates the five paper cases for each candidate).
--scenario applies the rules to that scenario's arm (`arm:`, docs/arm.md), judging
Lambda on its five cases with its trajectory and disturbance (engine fused).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from fjr_drake.design.tuning import alpha_rule, input_weight_rule
from fjr_drake.laws.backstepping import BacksteppingConstants
from fjr_drake.laws.baseline import BaselineConstants, best_omega
from fjr_drake.model.params import ArmParams
from fjr_drake.output.jsonio import jsonable
from fjr_drake.scenario.scenario import load_scenario
from fjr_drake.sim.arm import resolve_scenario
from fjr_drake.studies.tuning import tune


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/tuning")
    parser.add_argument("--quick", action="store_true", help="skip the SDPs and the Lambda search")
    parser.add_argument("--scenario", help="a scenario YAML whose arm to tune (default: paper's)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = None
    arm = ArmParams()
    if args.scenario:
        # its arm and its trajectory; the constants of TUNED_CONSTANTS the rules recompute
        base = resolve_scenario(replace(load_scenario(args.scenario), engine="fused"))
        arm = base.nominal
    if args.quick:
        result = {
            "d": input_weight_rule(arm),
            "alpha": alpha_rule(arm)["alpha"],
            "omega": best_omega(arm) if base is None else best_omega(arm, base.trajectory.qf),
        }
    else:
        result = tune(arm, base)
    (out / "tuning.json").write_text(json.dumps(jsonable(result), indent=2))
    in_use = BacksteppingConstants() if base is None else base.backstepping
    omega = BaselineConstants().omega if base is None else base.baseline.omega
    print(f"in use: Lambda {in_use.lam[0]:g}, alpha {in_use.alpha1:g}, baseline omega "
          f"{omega:g}; by the rules: " + ", ".join(
              f"{k} {v:g}" for k, v in result.items() if k != "record"))  # fmt: skip
    print(f"wrote {out / 'tuning.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
