"""`fjr bench`: side-by-side timings of the closed loop, medians in one process.

1. the default Drake path (modular diagram, compiled equations) for one reference
   run, the paper's nominal scenario with the proposed controller over 4 s;
   also the fused engine, and optionally the all-Python modular engine;
2. the same closed loop through `scipy.integrate.solve_ivp` (RK45 and LSODA, the
   faster of those that reach the accuracy target is kept) on a plain numpy
   right-hand side: the package's pure functions, the way a python-control user
   would write it;
3. the sweep throughput in samples per second, for 1 and 2 workers;
4. the accuracy: every path's tracking error against a tight reference run
   (RK5, accuracy 1e-10) must stay within 1e-5 rad.
"""

from __future__ import annotations

import itertools
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from fjr_drake.laws.backstepping import backstepping_torque
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import reference_at
from fjr_drake.scenario.uncertainty import Uncertainty
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.simulate import simulate
from fjr_drake.studies.sweep.config import SweepConfig
from fjr_drake.studies.sweep.driver import run_sweep

__all__ = ["ACCURACY_TARGET", "bench_table", "run_bench", "scipy_closed_loop", "sweep_throughput"]

ACCURACY_TARGET = 1e-5  # rad, issue 6
SCIPY_RTOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)


def _median_time(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times, out


def scipy_closed_loop(scenario: Scenario, method: str, rtol: float, atol: float):
    """The closed loop through solve_ivp; returns (t, x) on the scenario's 1 ms grid."""
    from scipy.integrate import solve_ivp

    plant = scenario.plant.params()
    nominal = ArmParams()
    gain = load_gain(scenario)
    consts = scenario.backstepping
    spec, dist = scenario.trajectory, scenario.disturbance

    def rhs(t, x, tau_ext):
        ref = reference_at(spec, t).ravel()
        tau, _ = backstepping_torque(x, ref, nominal, gain, consts)
        return dyn.state_derivative(x, tau, plant, tau_ext)

    n = round(scenario.t_end / scenario.log_period) + 1
    grid = np.linspace(0.0, scenario.t_end, n)
    # integrate piecewise, so that no step crosses a pulse edge; the disturbance
    # is constant on each piece
    edges = sorted({0.0, scenario.t_end, *dist.edges(scenario.t_end)})
    x = dyn.static_equilibrium(np.asarray(spec.q0, float), plant)
    out = np.zeros((8, n))
    for a, b in itertools.pairwise(edges):
        inside = (grid >= a) & (grid <= b)
        t_eval = np.union1d(grid[inside], [b])
        tau_ext = dist.value_at(0.5 * (a + b))
        sol = solve_ivp(
            rhs, (a, b), x, method=method, rtol=rtol, atol=atol, t_eval=t_eval, args=(tau_ext,)
        )
        if not sol.success:
            raise RuntimeError(f"solve_ivp {method} failed: {sol.message}")
        out[:, inside] = sol.y[:, np.isin(sol.t, grid[inside])]
        x = sol.y[:, -1]
    return grid, out


def run_bench(repeats: int = 3, include_python: bool = False, sweep_samples: int = 100):
    scenario = Scenario()
    gain = load_gain(scenario)
    results: dict = {"repeats": repeats, "scenario": "paper nominal, proposed, 4 s"}

    tight = Scenario(engine="compiled")
    tight.simulator.integration_scheme = "runge_kutta5"
    tight.simulator.accuracy = 1e-10
    reference = simulate(tight, gain=gain)
    e_ref = reference.q - reference.q_desired

    def deviation(q, q_d):
        return float(np.max(np.abs((q - q_d) - e_ref)))

    errors = {}
    for key, engine in (("drake_run_s", "auto"), ("fused_run_s", "fused")):
        sc = Scenario(engine=engine)
        simulate(sc, gain=gain)  # warm-up: compile and cache the C code
        med, times, run = _median_time(lambda sc=sc: simulate(sc, gain=gain), repeats)
        results[key], results[key + "_all"] = med, times
        errors[engine] = deviation(run.q, run.q_desired)
    if include_python:
        sc = Scenario(engine="python")
        med, times, run = _median_time(lambda: simulate(sc, gain=gain), 1)
        results["python_run_s"] = med
        errors["python"] = deviation(run.q, run.q_desired)

    # For each method, the loosest tolerance of the ladder that still meets the
    # accuracy target: "the same accuracy" as the Drake paths, generous to scipy.
    q_d = np.array([reference_at(scenario.trajectory, ti)[0] for ti in reference.t]).T
    scipy_runs = {}
    for method in ("RK45", "LSODA"):
        for rtol in SCIPY_RTOLS:
            med, _, (_, x) = _median_time(
                lambda m=method, r=rtol: scipy_closed_loop(scenario, m, r, r * 1e-2), 1
            )
            err = deviation(x[0:2], q_d)
            scipy_runs[method] = {"run_s": med, "error_vs_reference_rad": err, "rtol": rtol}
            if err <= ACCURACY_TARGET:
                break
    ok = {m: v for m, v in scipy_runs.items() if v["error_vs_reference_rad"] <= ACCURACY_TARGET}
    best = min(ok or scipy_runs, key=lambda m: scipy_runs[m]["run_s"])
    if repeats > 1:  # the chosen method, timed like the Drake paths
        rtol = scipy_runs[best]["rtol"]
        med, _, _ = _median_time(
            lambda: scipy_closed_loop(scenario, best, rtol, rtol * 1e-2), repeats
        )
        scipy_runs[best]["run_s"] = med
    results["scipy_methods"] = scipy_runs
    results["scipy_method"] = best
    results["scipy_run_s"] = scipy_runs[best]["run_s"]
    results["speedup_vs_scipy"] = results["scipy_run_s"] / results["drake_run_s"]
    results["speedup_fused_vs_scipy"] = results["scipy_run_s"] / results["fused_run_s"]

    results["sweep_samples_per_s"] = sweep_throughput(sweep_samples)
    results["errors_vs_reference_rad"] = errors
    results["max_error_vs_reference_rad"] = max(errors.values())
    results["accuracy_target_rad"] = ACCURACY_TARGET
    return results


def sweep_throughput(n_samples: int) -> dict:
    """Samples per second of `fjr sweep --engine batched --level 0.2`, 1 and 2 workers.

    Everything a sweep does is included (local Dask cluster, SQLite, metrics),
    except the process start; `docs/performance.md` has the whole-command time.
    """
    config = SweepConfig(0, "proposed", Scenario(), Uncertainty.uniform(0.2), engine="batched")
    out = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            summary = run_sweep(
                Path(tmp) / "bench.db", n_samples, config, workers=workers, progress=False
            )
        out[str(workers)] = summary.rate
    return out


def bench_table(results: dict) -> str:
    """The results as a markdown table."""
    lines = [
        "| measure | value |",
        "|---|---|",
        f"| default Drake path, one 4 s run (median of {results['repeats']}) "
        f"| {results['drake_run_s']:.3f} s |",
        f"| fused engine, one run (median) | {results['fused_run_s']:.3f} s |",
    ]
    if "python_run_s" in results:
        lines.append(f"| all-Python modular engine, one run | {results['python_run_s']:.2f} s |")
    for m, v in results["scipy_methods"].items():
        lines.append(
            f"| scipy solve_ivp {m} (rtol {v['rtol']:g}) | {v['run_s']:.2f} s, "
            f"error {v['error_vs_reference_rad']:.1e} rad |"
        )
    lines += [
        f"| speedup vs scipy ({results['scipy_method']}), default path "
        f"| {results['speedup_vs_scipy']:.1f}x |",
        f"| speedup vs scipy, fused | {results['speedup_fused_vs_scipy']:.1f}x |",
    ]
    for w, rate in results["sweep_samples_per_s"].items():
        lines.append(f"| sweep throughput, {w} worker(s) | {rate:.1f} samples/s |")
    lines.append(
        f"| max tracking-error deviation from the RK5 1e-10 reference "
        f"| {results['max_error_vs_reference_rad']:.1e} rad (target {ACCURACY_TARGET:g}) |"
    )
    return "\n".join(lines)
