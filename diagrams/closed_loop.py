"""Closed-loop diagram of the paper: trajectory source -> controller -> arm, with the
disturbance source and 1 ms loggers. A thin layer over `fjr_drake.sim`: one run, its
log, its block diagram and its figure (angles, errors, torques; `fjr run`'s).

    python diagrams/closed_loop.py --controller proposed --t-end 4.0 --out out/closed_loop
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.output.plotting import run_figure
from fjr_drake.scenario.scenario import CONTROLLERS, Scenario
from fjr_drake.sim.simulate import simulate
from fjr_drake.studies.paper import write_block_diagram


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", choices=CONTROLLERS, default="proposed")
    parser.add_argument("--t-end", type=float, default=4.0, help="s")
    parser.add_argument("--out", default="out/closed_loop", help="output directory")
    args = parser.parse_args(argv)
    out = Path(args.out)
    scenario = replace(Scenario(), controller=args.controller, t_end=args.t_end)
    result = simulate(scenario)
    npz = result.save_npz(out / "runs" / f"{scenario.label}.npz")
    diagram = write_block_diagram(scenario, out)
    figure = run_figure(npz, out / "run.png", title=f"{scenario.label}: the closed loop")
    row = evaluate(result)
    print(f"{scenario.label}: ok={result.ok} rms_error={row['rms_error']:.3g} rad")
    print(f"wrote {npz}, {diagram}, {figure}")
    return 0 if result.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
