"""Fewer evaluations inside Drake's Simulator: the ways in, measured (issue 13).

    python scripts/stepping_study.py --json out/stepping_study.json

The reference run (paper nominal, proposed law, 4 s), one arm, each way timed
in this process (medians of --repeats), its link angles compared with a Drake
RK5 run at accuracy 1e-10 on the 1 ms grid:

(a) the fused loop as one continuous system (`FusedArmLoop`) under each of
    Drake's error-controlled integrators, explicit and implicit, at the
    loosest accuracy of a ladder within 1e-6 rad. No logger stops the
    integrator: a monitor records the step ends, and the 1 ms samples are a
    cubic Hermite interpolation of them (outside the timing). The implicit
    schemes get their Jacobian by finite differences; whether pydrake lets
    one choose another scheme is recorded (`jacobian_scheme`).
(b) the sampled-data model: the controller sampled and held at a period T
    (the realism work's `control_period`, modular diagram), the plant
    continuous; its error against the continuous loop is the model's, not
    the integrator's, and it grows with T.
(c) the loop advanced by compiled code in a periodic discrete update
    (`SteppedArmLoop`, the chosen way), for each Runge-Kutta pair and
    tolerance, and the update period's effect on the cost (not on the numbers).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pydrake.systems import analysis
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import TrajectorySource

from fjr_drake.laws.reference import REFERENCE_DERIVATIVES
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import make_disturbance, make_trajectory
from fjr_drake.sim.batched import simulate_batch
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.simulate import simulate
from fjr_drake.systems.fused import FusedArmLoop, StepperSettings

TARGET = 1e-6  # rad
SCHEMES = (
    "runge_kutta3",
    "bogacki_shampine3",
    "runge_kutta5",
    "radau3",
    "radau1",
    "implicit_euler",
    "velocity_implicit_euler",
)
ACCURACIES = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)


def reference(scenario: Scenario, gain) -> np.ndarray:
    tight = replace(scenario, engine="compiled")
    tight.simulator = SimulatorConfig(
        integration_scheme="runge_kutta5",
        accuracy=1e-10,
        max_step_size=1e-2,
        use_error_control=True,
        target_realtime_rate=0.0,
        publish_every_time_step=False,
    )
    return simulate(tight, gain=gain).x


def continuous(scenario: Scenario, gain, scheme: str, accuracy: float, max_wall: float) -> dict:
    """(a): one arm of `FusedArmLoop` under Drake's `scheme`, no logger; step ends recorded."""
    builder = DiagramBuilder()
    loop = builder.AddSystem(FusedArmLoop(scenario, [scenario.plant.params()], gain))
    trajectory = make_trajectory(scenario.trajectory, scenario.t_end)
    ref = builder.AddSystem(
        TrajectorySource(trajectory, output_derivative_order=REFERENCE_DERIVATIVES)
    )
    dist_traj = make_disturbance(scenario.disturbance, scenario.t_end)
    dist = builder.AddSystem(TrajectorySource(dist_traj))
    builder.Connect(ref.get_output_port(), loop.reference_port)
    builder.Connect(dist.get_output_port(), loop.disturbance_port)
    diagram = builder.Build()
    simulator = Simulator(diagram, diagram.CreateDefaultContext())
    config = scenario.simulator
    ApplySimulatorConfig(
        SimulatorConfig(
            integration_scheme=scheme,
            accuracy=accuracy,
            max_step_size=config.max_step_size,
            use_error_control=True,
            target_realtime_rate=0.0,
            publish_every_time_step=False,
        ),
        simulator,
    )
    records: list = []
    stop: list = []
    start = time.perf_counter()
    loop_context = loop.GetMyContextFromRoot(simulator.get_context())

    def monitor(root):
        records.append((root.get_time(), loop_context.get_continuous_state_vector().CopyToVector()))
        if time.perf_counter() - start > max_wall:
            stop.append("wall budget")
            return EventStatus.ReachedTermination(loop, "wall budget")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    try:
        simulator.Initialize()
        for edge in [*scenario.disturbance.edges(scenario.t_end), scenario.t_end]:
            simulator.AdvanceTo(edge)
            if stop:
                break
    except RuntimeError as exc:
        stop.append(str(exc).strip().splitlines()[-1][:200])
    wall = time.perf_counter() - start
    integrator = simulator.get_integrator()
    row = {
        "scheme": scheme,
        "accuracy": accuracy,
        "wall_s": wall,
        "finished": not stop,
        "stop": stop[-1] if stop else "",
        "steps": integrator.get_num_steps_taken(),
        "derivative_evaluations": integrator.get_num_derivative_evaluations(),
    }
    summary = (
        dict(integrator.GetStatisticsSummary())
        if hasattr(integrator, "GetStatisticsSummary")
        else {}
    )
    for key in (
        "integrator_num_derivative_evaluations_for_jacobian",
        "integrator_num_jacobian_evaluations",
        "integrator_num_newton_raphson_iterations",
        "integrator_num_iteration_matrix_factorizations",
    ):
        if key in summary:
            row[key.replace("integrator_num_", "")] = summary[key]
    row["error_rad"] = math.nan
    if not stop:
        row["q"] = _hermite(loop, records, scenario, trajectory, dist_traj)
    return row


def _hermite(loop, records, scenario, trajectory, dist_traj) -> np.ndarray:
    """q on the 1 ms grid from the step ends, cubic Hermite on each step (the derivative
    from the compiled loop, with the disturbance of the step's middle)."""
    t = np.array([r[0] for r in records])
    x = np.array([r[1] for r in records])
    t, first = np.unique(t, return_index=True)
    x = x[first]
    grid = np.arange(round(scenario.t_end / scenario.log_period) + 1) * scenario.log_period
    params = np.array(scenario.plant.params().to_vector())

    def xdot(times, states, dist_times):
        ref = np.vstack(
            [trajectory.vector_values(times)]
            + [
                trajectory.derivative(k).vector_values(times)
                for k in range(1, REFERENCE_DERIVATIVES + 1)
            ]
        )
        rows = np.column_stack(
            [states, ref.T, dist_traj.vector_values(dist_times).T, np.tile(params, (len(times), 1))]
        )
        return loop.function.batch(rows)[:, : loop.width]

    mid = 0.5 * (t[:-1] + t[1:])
    f0, f1 = xdot(t[:-1], x[:-1], mid), xdot(t[1:], x[1:], mid)
    k = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 2)
    h = t[k + 1] - t[k]
    th = ((grid - t[k]) / h)[:, None]
    q = (
        (2 * th**3 - 3 * th**2 + 1) * x[k]
        + (th**3 - 2 * th**2 + th) * h[:, None] * f0[k]
        + (-2 * th**3 + 3 * th**2) * x[k + 1]
        + (th**3 - th**2) * h[:, None] * f1[k]
    )
    return q[:, 0:2].T


def jacobian_scheme() -> dict:
    """What pydrake offers to choose an implicit integrator's Jacobian."""
    from pydrake.systems.framework import LeafSystem

    class Tiny(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareContinuousState(1)

        def DoCalcTimeDerivatives(self, context, derivatives):
            derivatives.get_mutable_vector().SetFromVector(
                -context.get_continuous_state_vector().CopyToVector()
            )

    sim = Simulator(Tiny())
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="radau3"), sim)
    integrator = sim.get_mutable_integrator()
    return {
        "implicit_classes_in_pydrake_analysis": [
            n for n in dir(analysis) if "Implicit" in n or "Radau" in n
        ],
        "radau3_integrator_python_type": type(integrator).__name__,
        "has_set_jacobian_computation_scheme": hasattr(
            integrator, "set_jacobian_computation_scheme"
        ),
        "fused_loop_supports_autodiff": hasattr(FusedArmLoop, "ToAutoDiffXd") and _autodiff_ok(),
    }


def _autodiff_ok() -> bool:
    try:
        FusedArmLoop(Scenario(), [ArmParams()], load_gain(Scenario())).ToAutoDiffXd()
    except RuntimeError:
        return False
    return True


def sampled(scenario: Scenario, gain, periods, x_ref) -> list[dict]:
    """(b): the controller sampled and held at T (modular diagram, realism)."""
    rows = []
    for period in periods:
        sc = replace(scenario, engine="compiled")
        sc.realism = replace(sc.realism, control_period=period)
        start = time.perf_counter()
        run = simulate(sc, gain=gain)
        rows.append(
            {
                "control_period_s": period,
                "wall_s": time.perf_counter() - start,
                "ok": run.ok,
                "error_rad": float(np.max(np.abs(run.x[0:2] - x_ref[0:2]))) if run.ok else None,
            }
        )
    return rows


def stepped(scenario: Scenario, gain, x_ref, repeats: int) -> dict:
    """(c): `SteppedArmLoop` for each pair and tolerance, and the period's cost."""
    from pydrake.systems.framework import DiagramBuilder as Builder

    from fjr_drake.systems.fused import SteppedArmLoop

    def counters(settings):
        builder = Builder()
        arms = [scenario.plant.params()]
        loop = builder.AddSystem(SteppedArmLoop(scenario, arms, gain, settings))
        diagram = builder.Build()
        sim = Simulator(diagram, diagram.CreateDefaultContext())
        sim.AdvanceTo(scenario.t_end)
        return loop.statistics(loop.GetMyContextFromRoot(sim.get_context()))

    out: dict = {"pairs": [], "periods": []}
    for method in ("bs3", "dp5"):
        for tol in (1e-5, 1e-6, 1e-7):
            settings = StepperSettings(method=method, rtol=tol, atol=tol)
            run = simulate_batch(scenario, [scenario.plant.params()], gain, settings=settings)
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                simulate_batch(scenario, [scenario.plant.params()], gain, settings=settings)
                times.append(time.perf_counter() - start)
            out["pairs"].append(
                {
                    "method": method,
                    "rtol": tol,
                    "atol": tol,
                    "median_s": statistics.median(times),
                    "error_rad": float(np.max(np.abs(run.x[0, 0:2] - x_ref[0:2]))),
                    **counters(settings),
                }
            )
    base = None
    for period in (0.001, 0.01, 0.05, 0.2, 1.0):
        settings = StepperSettings(period=period)
        run = simulate_batch(scenario, [scenario.plant.params()], gain, settings=settings)
        base = run.x if base is None else base
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            simulate_batch(scenario, [scenario.plant.params()], gain, settings=settings)
            times.append(time.perf_counter() - start)
        out["periods"].append(
            {
                "period_s": period,
                "python_callbacks": math.ceil(scenario.t_end / period - 1e-9),
                "median_s": statistics.median(times),
                "same_numbers": bool(np.array_equal(run.x, base)),
            }
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--max-wall", type=float, default=30.0, help="per continuous run (s)")
    ap.add_argument("--json")
    args = ap.parse_args()
    scenario = Scenario()
    gain = load_gain(scenario)
    x_ref = reference(scenario, gain)
    out: dict = {"load_at_start": _load(), "jacobian_scheme": jacobian_scheme()}

    ladder, best = [], {}
    for scheme in SCHEMES:
        for accuracy in ACCURACIES:
            row = continuous(scenario, gain, scheme, accuracy, args.max_wall)
            q = row.pop("q", None)
            if q is not None:
                row["error_rad"] = float(np.max(np.abs(q - x_ref[0:2])))
            ladder.append(row)
            print(json.dumps(row), flush=True)
            if not row["finished"]:
                break
            if row["error_rad"] <= TARGET:
                best[scheme] = accuracy
                break
    out["continuous_ladder"] = ladder
    timed = {}
    for scheme, accuracy in best.items():
        walls = [
            continuous(scenario, gain, scheme, accuracy, args.max_wall)["wall_s"]
            for _ in range(args.repeats)
        ]
        timed[scheme] = {"accuracy": accuracy, "median_s": statistics.median(walls)}
    out["continuous_best"] = timed
    out["sampled"] = sampled(scenario, gain, (1e-3, 5e-4, 2.5e-4, 1e-4), x_ref)
    out["stepped"] = stepped(Scenario(engine="fused"), gain, x_ref, args.repeats)
    out["load_at_end"] = _load()
    text = json.dumps(out, indent=2)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text)
    print(json.dumps({k: v for k, v in out.items() if k != "continuous_ladder"}, indent=1))


def _load() -> float:
    import os

    return os.getloadavg()[0]


if __name__ == "__main__":
    main()
