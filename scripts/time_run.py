"""One reference run (paper nominal, proposed, 4 s) by one path, for whole-process timing.

    python scripts/time_run.py --path fused          # or: auto, python, scipy-LSODA, scipy-RK45
    python scripts/time_run.py --path auto --t-end 0.5

Prints the path, the in-process wall time of the run and its tracking-error RMS.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import reference_at
from fjr_drake.sim.simulate import simulate
from fjr_drake.studies.bench import scipy_closed_loop

PATHS = ("auto", "compiled", "python", "fused", "scipy-LSODA", "scipy-RK45")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--path", choices=PATHS, default="auto")
    parser.add_argument("--t-end", type=float, default=4.0)
    parser.add_argument("--rtol", type=float, default=1e-6, help="scipy paths only")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    if args.path.startswith("scipy-"):
        scenario = Scenario(t_end=args.t_end)
        t, x = scipy_closed_loop(scenario, args.path[6:], args.rtol, args.rtol * 1e-2)
        q_d = np.array([reference_at(scenario.trajectory, ti)[0] for ti in t]).T
        e = x[0:2] - q_d
    else:
        run = simulate(Scenario(t_end=args.t_end, engine=args.path))
        e = run.q - run.q_desired
    wall = time.perf_counter() - start
    print(f"{args.path}: {wall:.3f} s, rms error {np.sqrt(np.mean(e**2)):.6e} rad")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
