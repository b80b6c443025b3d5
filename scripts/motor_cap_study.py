"""The improved law's motor cap on an arm with heavy motors: peak torque against recovery.

    python scripts/motor_cap_study.py [--scenario scenarios/arms/heavy_motors.yaml]
        [--ratios 1.5,2,2.5,3,4] [--cases nominal,mass_m20]

The period rule caps the motor loops' rate alpha at MOTOR_ALPHA_RATIO (3) times the arm's
slowest motor frequency, and the s-loop and Lambda with it (`design.period`). This study
runs the improved law with that ratio set to each of `--ratios` (in this process only; the
designs go to a directory of their own per ratio under the cache, since the cache key does not hold
the constant) on the given cases of the paper's experiment, and prints per ratio alpha,
Lambda, the peak torque against the arm's limit and the recovery against its target: the
evidence of whether some cap meets both the torque limit and the recovery targets.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios/arms/heavy_motors.yaml"))
    parser.add_argument("--ratios", default="1.5,2,2.5,3,4")
    parser.add_argument("--cases", default="nominal,mass_m20")
    args = parser.parse_args(argv)
    ratios = [float(r) for r in args.ratios.split(",")]
    cases = args.cases.split(",")

    from fjr_drake.analysis.evaluate import evaluate
    from fjr_drake.analysis.targets import targets_for, torque_scale
    from fjr_drake.cache import cache_dir
    from fjr_drake.design import period
    from fjr_drake.scenario.scenario import PAPER_CASES, PlantSpec, load_scenario
    from fjr_drake.sim.arm import arm_improved, resolve_scenario
    from fjr_drake.sim.simulate import simulate

    base = resolve_scenario(load_scenario(args.scenario))
    root = cache_dir() / "motor_cap_study"  # per ratio: the cache key does not hold it
    print("ratio | alpha [1/s] | Lambda [1/s] | case | peak tau [N m] (limit) | recovery [s] "
          "(target) | osc. | final err. [rad]")  # fmt: skip
    for ratio in ratios:
        period.MOTOR_ALPHA_RATIO = ratio
        os.environ["FJR_CACHE_DIR"] = str(root / f"r{ratio:g}")
        try:
            improved, record = arm_improved(dataclasses.replace(base, controller="improved"))
        except ValueError as exc:  # the rule's own refusal (Lambda below its floor)
            print(f"{ratio:g} | refused: {exc}", flush=True)
            continue
        for case in cases:
            sc = dataclasses.replace(improved, name=case, plant=PAPER_CASES[case])
            row = evaluate(simulate(sc))
            targets = targets_for(sc.plant == PlantSpec(), torque_scale(sc.nominal))
            print(
                f"{ratio:g} | {record['alpha']:.4g} | {record['lam']:.3g} | {case} | "
                f"{row['peak_torque']:.4g} ({targets['peak_torque']:.4g}) | "
                f"{row['recovery_time']:.3g} ({targets['recovery_time']:g}) | "
                f"{row['oscillations']} | {row['final_error']:.2g}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
