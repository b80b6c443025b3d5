"""The Z1's improved law against plants between the paper's cases: the stiffness and mass
factors at which its run diverges (the design of studies/otherarms/z1.yaml, cached).

    python studies/otherarms/z1_margin.py [--engine fused]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from fjr_drake.scenario.scenario import PlantSpec, load_scenario
from fjr_drake.sim.arm import resolve_scenario
from fjr_drake.sim.simulate import simulate

HERE = Path(__file__).resolve().parent


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--engine", default="fused")
    parser.add_argument("--controller", default="improved")
    args = parser.parse_args()
    base = load_scenario(HERE / "z1.yaml")
    base = dataclasses.replace(base, controller=args.controller, engine=args.engine)
    base = resolve_scenario(base)
    rows = []
    for kind in ("stiffness", "mass"):
        for f in (0.8, 0.85, 0.9, 0.95, 1.05, 1.1, 1.2):
            sc = dataclasses.replace(base, plant=PlantSpec(**{kind: f}), name=f"{kind}_{f}")
            log = simulate(sc)
            row = {"plant": f"{kind} x{f}", "ok": bool(log.ok)}
            if log.ok:
                row["final_error"] = float(
                    np.max(np.abs(log.x[: log.x.shape[0] // 4, -1] - np.asarray(sc.trajectory.qf)))
                )
            else:
                row["failed"] = log.error[:160]
            rows.append(row)
            print(rows[-1], flush=True)
    (HERE / f"z1_margin_{args.controller}_{args.engine}.json").write_text(
        json.dumps(rows, indent=2)
    )


if __name__ == "__main__":
    main()
