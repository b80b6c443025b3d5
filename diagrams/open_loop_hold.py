"""Open-loop diagram: the arm held at a static equilibrium by a constant torque.

    ConstantVectorSource(G(q0)) --tau--> FlexibleJointArm --state--> VectorLogSink (1 ms)

With a small initial link speed the arm swings about the pose. Prints the
drift of q and writes the log. A check of the plant alone (issue 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from fjr_drake import ArmParams, FlexibleJointArm
from fjr_drake.model import dynamics as dyn


def build(params: ArmParams, q0, log_period: float = 1e-3):
    builder = DiagramBuilder()
    arm = builder.AddNamedSystem("plant", FlexibleJointArm(params))
    torque = builder.AddNamedSystem(
        "hold_torque", ConstantVectorSource(dyn.equilibrium_torque(np.asarray(q0), params))
    )
    builder.Connect(torque.get_output_port(), arm.GetInputPort("tau"))
    logger = LogVectorOutput(arm.GetOutputPort("state"), builder, log_period)
    return builder.Build(), arm, logger


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-end", type=float, default=1.0)
    parser.add_argument("--q0", type=float, nargs=2, default=[0.5, -0.4])
    parser.add_argument("--dq0", type=float, nargs=2, default=[0.0, 0.0])
    parser.add_argument("--out", default="out/open_loop_hold")
    args = parser.parse_args(argv)
    params = ArmParams()
    diagram, arm, logger = build(params, args.q0)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    x0 = dyn.static_equilibrium(np.asarray(args.q0), params)
    x0[4:6] = args.dq0
    arm.set_state(arm.GetMyMutableContextFromRoot(context), x0)
    simulator.AdvanceTo(args.t_end)
    log = logger.FindLog(context)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "hold.npz", t=log.sample_times(), x=log.data())
    drift = np.max(np.abs(log.data()[0:2] - np.asarray(args.q0)[:, None]))
    print(f"held {args.t_end} s at q0 = {args.q0}: max |q - q0| = {drift:.3e} rad -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
