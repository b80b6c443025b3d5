"""`fjr bench`: the closed loop side by side with its peers, medians and ratios in one process.

1. One reference run (the paper's nominal scenario, proposed law, 4 s) by each
   path, timed interleaved (one run of each path per round, medians over the
   rounds): the default Drake path (modular diagram, compiled equations), the
   fused engine (`engine: fused`, the stepped loop), the modular diagram logged
   at its steps (`simulate(..., log="steps")`, opt-in), the fused loop as one
   continuous system under Drake's RK3 (the fused engine before issue 13), and
   the peer a performance-minded control engineer would pick: the same loop in
   CasADi, integrated by CVODES (BDF, exact AD Jacobian), interpreted and compiled
   (`studies.casadi_peer`). Every run returns the same logs: the states and the
   torque on the 1 ms grid (the peer's torque by its mapped torque function).
2. Matching accuracy (issue 23): each path's tracking error against a tight
   reference run (Drake RK5, accuracy 1e-10) is measured first, and so is the
   peer's down a ladder of CVODES tolerances (rtol = atol, `CASADI_LADDER`); each
   path is timed against the peer, compiled and interpreted, at the tolerance whose
   error is closest to the path's (on a log scale: `matching_tolerance`). Its
   ratios are to those (`ratios`), and, as a second row, to the peer at the
   tolerances the earlier benchmarks used (TIGHT, 2e-10 rad from RK5). The improved
   law (issue 12) is timed in the same rounds on the default path and the fused
   engine (`improved_*`; `improved_cost`, its time over the paper's law's).
3. The default path's floor (issue 23): the same diagram around empty Python
   systems (`studies.floor`), timed in the same rounds, priced at the default
   path's own callback count.
4. The same loop through `scipy.integrate.solve_ivp` (RK45 and LSODA, the
   loosest tolerance of a ladder that meets the accuracy target) on a plain
   numpy right-hand side: the package's pure functions.
5. Sweep throughput: the samples of `fjr sweep --samples N --level 0.2
   --workers 2` without --engine (a new DB: the fused engine), beside a
   CasADi sweep of the same samples (compiled CVODES at the fused engine's
   matching tolerance, each row made like `fjr sweep`'s, `analysis.evaluate`
   included) in a pool of 2 forked processes; both include their workers'
   start; 5 interleaved rounds, the target the median of the rounds' own ratios
   (`sweep_comparison`). Also the fused engine's block size against throughput,
   in this process.
6. The accuracy: every path within 1e-5 rad of the reference, the peer within
   1e-6 rad at the tolerances timed.
"""

from __future__ import annotations

import functools
import itertools
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_drake.codegen.tape import compiler
from fjr_drake.laws.backstepping import backstepping_torque
from fjr_drake.model import dynamics as dyn
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import reference_at
from fjr_drake.scenario.uncertainty import Uncertainty
from fjr_drake.sim.batched import simulate_batch
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.simulate import advance, collect, make_simulator, simulate
from fjr_drake.studies import casadi_peer
from fjr_drake.studies import floor as floor_study
from fjr_drake.studies.sweep.config import STORED_METRICS, SweepConfig, draw_factors
from fjr_drake.studies.sweep.driver import run_sweep
from fjr_drake.studies.sweep.local import forked_local_workers
from fjr_drake.studies.sweep.store import SweepStore, resume_options
from fjr_drake.studies.sweep.worker import run_fused

__all__ = [
    "ACCURACY_TARGET",
    "PEER_ACCURACY",
    "bench_table",
    "headline",
    "matching_tolerance",
    "peer_key",
    "run_bench",
    "scipy_closed_loop",
    "sweep_comparison",
]

ACCURACY_TARGET = 1e-5  # rad, issue 6: every fast path
PEER_ACCURACY = 1e-6  # rad, issue 13: the CasADi peer
SCIPY_RTOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
#: CVODES's tolerances (rtol = atol) of the matching-accuracy search (issue 23)
CASADI_LADDER = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
CASADI_MODES = ("compiled", "interpreted")
#: The issue's targets (issue 23): the fused engine over the compiled peer at matching
#: accuracy, the default path over its pydrake floor, `fjr sweep` over the CasADi sweep.
TARGETS = {"fused_run_s": 0.5, "drake_run_s_floor": 2.0, "sweep": 1.5}
#: The paths of the paper's law that are matched with a peer (the improved law has none:
#: the CasADi loop traces the backstepping laws and the baseline).
MATCHED_PATHS = ("fused_run_s", "drake_run_s", "drake_steps_run_s", "fused_continuous_run_s")


def _median_time(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times, out


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover
        return float("nan")


def scipy_closed_loop(scenario: Scenario, method: str, rtol: float, atol: float):
    """The closed loop through solve_ivp; returns (t, x) on the scenario's 1 ms grid."""
    from scipy.integrate import solve_ivp

    plant = scenario.plant_params()
    nominal = scenario.nominal
    gain = load_gain(scenario)
    consts = scenario.backstepping
    spec, dist = scenario.trajectory, scenario.disturbance

    def rhs(t, x, ext):
        ref = reference_at(spec, t).ravel()
        tau, _ = backstepping_torque(x, ref, nominal, gain, consts)
        return dyn.state_derivative(x, tau, plant, ext[:2], ext[2:])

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
        ext = dist.sides(dist.value_at(0.5 * (a + b)))  # the link and motor sides
        sol = solve_ivp(
            rhs, (a, b), x, method=method, rtol=rtol, atol=atol, t_eval=t_eval, args=(ext,)
        )
        if not sol.success:
            raise RuntimeError(f"solve_ivp {method} failed: {sol.message}")
        out[:, inside] = sol.y[:, np.isin(sol.t, grid[inside])]
        x = sol.y[:, -1]
    return grid, out


def _drake_default(scenario, gain):
    """The default path, with the integrator's counters."""

    def run():
        prepared = make_simulator(scenario, gain=gain)
        advance(prepared)
        result = collect(prepared)
        integrator = prepared.simulator.get_integrator()
        result.counters = {
            "steps": integrator.get_num_steps_taken(),
            "derivative_evaluations": integrator.get_num_derivative_evaluations(),
            "publishes": prepared.simulator.get_num_publishes(),
        }
        return result

    return run


def _quiet(message: str) -> None:
    """The default `say` of the bench: no progress."""


def peer_key(mode: str, rtol: float, atol: float, torque: bool = True) -> str:
    """The results key of the peer in `mode` at (rtol, atol): "casadi_compiled_1e-08_run_s";
    the earlier benchmarks' TIGHT keeps its old keys ("casadi_run_s" interpreted,
    "casadi_compiled_run_s"); without the torque map: "..._integration_run_s"."""
    if (rtol, atol) == casadi_peer.TIGHT and torque:
        return "casadi_run_s" if mode == "interpreted" else "casadi_compiled_run_s"
    tol = f"{rtol:g}" if rtol == atol else f"{rtol:g}_{atol:g}"
    return f"casadi_{mode}_{tol}_{'run' if torque else 'integration_run'}_s"


def matching_tolerance(error: float, ladder: list[dict], mode: str) -> float:
    """The ladder's tolerance (rtol = atol) in `mode` whose error against the reference is
    closest to `error` on a log scale (equal distances: the tighter one)."""
    rows = [r for r in ladder if r["mode"] == mode]
    if not rows:
        raise ValueError(f"no {mode} rows in the CasADi ladder")

    def distance(row):
        return (abs(np.log10(row["error_vs_reference_rad"] / error)), row["rtol"])

    return min(rows, key=distance)["rtol"]


def _casadi_ladder(scenario, gain, e_ref, modes, say=_quiet) -> tuple[list[dict], dict]:
    """CVODES at rtol = atol down `CASADI_LADDER` in each mode: counts and errors against
    the reference (one run each, with the torque); and the loops, by (mode, tolerance)."""
    rows, loops = [], {}
    for mode in modes:
        say(f"CasADi {mode}: the tolerance ladder, {len(CASADI_LADDER)} runs")
        for tol in CASADI_LADDER:
            loop = casadi_peer.CasadiLoop(scenario, mode, tol, tol, gain=gain)
            run = loop.run(torque=True)
            e = run.q - loop.reference()[0:2]
            loops[(mode, tol, tol)] = loop
            rows.append(
                {
                    "mode": mode,
                    "rtol": tol,
                    "atol": tol,
                    "error_vs_reference_rad": float(np.max(np.abs(e - e_ref))),
                    "cvodes": run.stats,
                }
            )
    return rows, loops


def _our_paths(scenario: Scenario, gain, improved=None) -> dict:
    """The package's paths on the reference run (callables returning a SimResult)."""
    paths: dict = {"drake_run_s": _drake_default(scenario, gain)}
    if improved is not None:
        imp = replace(scenario, controller="improved")
        paths["improved_drake_run_s"] = _drake_default(imp, improved[0])
        imp_fused = replace(imp, engine="fused")
        paths["improved_fused_run_s"] = lambda: simulate(imp_fused, gain=improved[0])
    if compiler() is not None:  # the opt-in log at the integrator's steps
        paths["drake_steps_run_s"] = lambda: simulate(scenario, gain=gain, log="steps")
    fused = replace(scenario, engine="fused")
    paths["fused_run_s"] = lambda: simulate(fused, gain=gain)
    paths["fused_continuous_run_s"] = lambda: simulate_batch(
        fused, [fused.plant_params()], gain, method="continuous"
    ).result(0)
    return paths


def _single_runs(
    scenario: Scenario, gain, repeats: int, include_python: bool, e_ref, improved=None,
    say=_quiet,
) -> dict:  # fmt: skip
    """Every path on the reference run, interleaved rounds, medians, errors and the
    matching peers (module docstring, 1 to 3).

    `improved`: (gain, e_ref) of the improved law, whose default path and fused engine
    are timed in the same rounds (keys `improved_*`, errors against its own reference).
    `say(message)` reports the progress."""
    paths = _our_paths(scenario, gain, improved)
    say(f"warm-up and errors: one run of each of {len(paths)} paths (compiles the C code)")
    errors, first = {}, {}
    for key, fn in paths.items():
        run = first[key] = fn()
        reference = improved[1] if key.startswith("improved_") else e_ref
        errors[key] = float(np.max(np.abs(run.q - run.q_desired - reference)))
    modes = CASADI_MODES if compiler() is not None else ("interpreted",)
    ladder, loops = _casadi_ladder(scenario, gain, e_ref, modes, say)
    matched: dict = {}
    peers: dict = {}
    for key in MATCHED_PATHS:
        if key not in errors:
            continue
        matched[key] = {}
        for mode in modes:
            tol = matching_tolerance(errors[key], ladder, mode)
            name = peer_key(mode, tol, tol)
            matched[key][mode] = {"key": name, "rtol": tol, "atol": tol}
            peers[name] = (mode, tol, tol, True)
    # the fused engine's compiled peer without its torque map too: what CVODES alone costs
    if "compiled" in modes and "fused_run_s" in matched:
        tol = matched["fused_run_s"]["compiled"]["rtol"]
        peers[peer_key("compiled", tol, tol, torque=False)] = ("compiled", tol, tol, False)
    for mode in modes:  # the earlier benchmarks' 1x, as a second row
        peers[peer_key(mode, *casadi_peer.TIGHT)] = (mode, *casadi_peer.TIGHT, True)
    for name, (mode, rtol, atol, torque) in peers.items():
        loop = loops.get((mode, rtol, atol))
        if loop is None:
            loop = loops[(mode, rtol, atol)] = casadi_peer.CasadiLoop(
                scenario, mode, rtol, atol, gain=gain
            )
            loop.run(torque=True)  # warm-up
        paths[name] = functools.partial(loop.run, torque=torque)
    empty = floor_study.empty_run(scenario)  # warm-up, and the counts
    paths["pydrake_floor_empty_run_s"] = lambda: floor_study.empty_run(scenario)
    times: dict = {key: [] for key in paths}
    last: dict = {}
    for k in range(repeats):
        say(f"round {k + 1} of {repeats}: one run of each of {len(paths)} paths")
        for key, fn in paths.items():
            start = time.perf_counter()
            last[key] = fn()
            times[key].append(time.perf_counter() - start)
    out: dict = {}
    for key, run in last.items():
        entry = {"median_s": statistics.median(times[key]), "times_s": times[key]}
        if key in peers:
            mode, rtol, atol, torque = peers[key]
            loop = loops[(mode, rtol, atol)]
            e = run.q - loop.reference()[0:2]
            entry.update(cvodes=run.stats, mode=mode, rtol=rtol, atol=atol, torque=torque)
            entry["error_vs_reference_rad"] = float(np.max(np.abs(e - e_ref)))
        elif key == "pydrake_floor_empty_run_s":
            entry["counts"] = {k: v for k, v in empty.items() if k != "wall_s"}
        else:
            entry["error_vs_reference_rad"] = errors[key]
            if key in ("drake_run_s", "improved_drake_run_s"):
                entry["counters"] = getattr(run, "counters", None)
        out[key] = entry
    if include_python:
        sc = replace(scenario, engine="python")
        med, times_p, run = _median_time(lambda: simulate(sc, gain=gain), 1)
        out["python_run_s"] = {
            "median_s": med,
            "times_s": times_p,
            "error_vs_reference_rad": float(np.max(np.abs(run.q - run.q_desired - e_ref))),
        }
    return {"runs": out, "ladder": ladder, "matched": matched}


def _fused_counters(scenario, gain) -> dict:
    """Steps, rejections, evaluations (and Jacobians) of the stepped loop on the run."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from fjr_drake.systems.fused import SteppedArmLoop

    builder = DiagramBuilder()
    loop = builder.AddSystem(SteppedArmLoop(scenario, [scenario.plant_params()], gain))
    diagram = builder.Build()
    simulator = Simulator(diagram, diagram.CreateDefaultContext())
    simulator.AdvanceTo(scenario.t_end)
    counters = loop.statistics(loop.GetMyContextFromRoot(simulator.get_context()))
    counters["python_callbacks"] = round(scenario.t_end / loop.period)
    counters["integrator"] = loop.settings.describe()
    return counters


def _scipy(scenario, repeats, q_d, e_ref) -> dict:
    """For each method, the loosest tolerance of the ladder within the accuracy target."""

    def deviation(q):
        return float(np.max(np.abs((q - q_d) - e_ref)))

    runs = {}
    for method in ("RK45", "LSODA"):
        for rtol in SCIPY_RTOLS:
            med, _, (_, x) = _median_time(
                lambda m=method, r=rtol: scipy_closed_loop(scenario, m, r, r * 1e-2), 1
            )
            err = deviation(x[0:2])
            runs[method] = {"run_s": med, "error_vs_reference_rad": err, "rtol": rtol}
            if err <= ACCURACY_TARGET:
                break
    ok = {m: v for m, v in runs.items() if v["error_vs_reference_rad"] <= ACCURACY_TARGET}
    best = min(ok or runs, key=lambda m: runs[m]["run_s"])
    if repeats > 1:
        rtol = runs[best]["rtol"]
        runs[best]["run_s"], _, _ = _median_time(
            lambda: scipy_closed_loop(scenario, best, rtol, rtol * 1e-2), repeats
        )
    return {"methods": runs, "best": best}


def _fjr_sweep_round(n_samples: int, workers: int, level: float) -> tuple[dict, dict]:
    """One `fjr sweep --samples N --level L --workers W --db NEW`: its rate and rows."""
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "bench.db"
        engine, block = resume_options(db)
        config = SweepConfig(
            0, "proposed", Scenario(), Uncertainty.uniform(level), engine=engine, block=block
        )
        load = _load()
        with forked_local_workers():  # as `fjr sweep` starts its local workers
            summary = run_sweep(db, n_samples, config, workers=workers, progress=False)
        with SweepStore(db, create=False) as store:
            rows = {r["sample_id"]: r for r in store.rows()}
    run = {
        "engine": engine,
        "block": block,
        "stepper": config.stepper,
        "samples_per_s": summary.rate,
        "wall_s": summary.wall_s,
        "failed": summary.failed,
        "load_before": load,
    }
    return run, rows


def sweep_comparison(
    n_samples: int,
    workers: int = 2,
    level: float = 0.2,
    before: bool = False,
    peer_tolerance: tuple[float, float] = casadi_peer.LOOSE,
    rounds: int = 5,
) -> dict:
    """`fjr sweep` without --engine against a CasADi sweep of the same samples, in
    `rounds` interleaved rounds (one sweep of each per round, which goes first
    alternating; medians of the rates, and `ratio`: the median of the rounds' own
    ratios, each of two sweeps run back to back under the same load: on the shared
    machine other jobs came and went within a bench, and one round's rates moved 2x).

    Ours: what `fjr sweep --samples N --level L --workers W --db NEW` runs (the
    engine and block of a new DB, `resume_options`; workers forked,
    `local.forked_local_workers`), through `run_sweep`: a local Dask cluster
    started for it, SQLite, metrics; the rate includes the cluster's start. The
    peer: `casadi_peer.casadi_sweep` (compiled CVODES at `peer_tolerance`, `fjr
    bench` passes the fused engine's matching one; interpreted without a compiler) in
    W forked processes, its rate including the pool's start. Also how far their
    metrics differ. `before`: also `--engine batched` (the fast sweep before issue
    13), the same samples, once."""
    out: dict = {"samples": n_samples, "workers": workers, "level": level, "rounds": rounds}
    mode = "compiled" if compiler() is not None else "interpreted"
    rtol, atol = peer_tolerance
    ours_runs, peer_runs = [], []
    config = SweepConfig(0, "proposed", Scenario(), Uncertainty.uniform(level), "fused")

    def peer_round() -> None:
        load = _load()
        peer = casadi_peer.casadi_sweep(n_samples, config, workers, mode, rtol, atol)
        peer["load_before"] = load
        peer_runs.append(peer)

    for k in range(rounds):
        if k % 2:
            peer_round()
        run, ours = _fjr_sweep_round(n_samples, workers, level)
        ours_runs.append(run)
        if not k % 2:
            peer_round()
    paired = [
        a["samples_per_s"] / b["samples_per_s"] for a, b in zip(ours_runs, peer_runs, strict=True)
    ]
    out["ratio_rounds"] = paired
    out["ratio"] = statistics.median(paired)
    theirs = {r["sample_id"]: r for r in peer_runs[-1]["rows"]}
    out["fjr_sweep"] = {
        **ours_runs[-1],
        "samples_per_s": statistics.median(r["samples_per_s"] for r in ours_runs),
        "samples_per_s_rounds": [r["samples_per_s"] for r in ours_runs],
    }
    last = peer_runs[-1]
    out["casadi"] = {
        "mode": mode,
        "rtol": rtol,
        "atol": atol,
        "samples_per_s": statistics.median(r["samples_per_s"] for r in peer_runs),
        "samples_per_s_rounds": [r["samples_per_s"] for r in peer_runs],
        "samples_per_s_without_startup": statistics.median(
            r["samples_per_s_without_startup"] for r in peer_runs
        ),
        "startup_s": statistics.median(r["startup_s"] for r in peer_runs),
        "failed": last["failed"],
        "processes_seen": last["processes_seen"],
        "cvodes_steps_median": statistics.median(r["cvodes_steps"] for r in last["rows"]),
        "load_before": [r["load_before"] for r in peer_runs],
    }
    if before:
        with tempfile.TemporaryDirectory() as tmp:
            old = SweepConfig(0, "proposed", Scenario(), Uncertainty.uniform(level), "batched")
            load = _load()
            with forked_local_workers():
                done = run_sweep(
                    Path(tmp) / "b.db", n_samples, old, workers=workers, progress=False
                )
        out["batched"] = {"samples_per_s": done.rate, "wall_s": done.wall_s, "load_before": load}
    same = all(ours[k]["params"] == theirs[k]["params"] for k in ours)
    diffs = {}
    for name in STORED_METRICS:
        a = np.array([ours[k]["metrics"].get(name, np.nan) for k in sorted(ours)], float)
        b = np.array([theirs[k]["metrics"].get(name, np.nan) for k in sorted(ours)], float)
        d = np.abs(a - b)
        if np.any(np.isfinite(d)):
            diffs[name] = float(np.nanmax(d))
    out["same_samples"] = same and set(ours) == set(theirs)
    out["max_metric_difference"] = diffs
    return out


def per_sample_costs(n_samples: int, peer_tolerance: tuple[float, float], rounds: int = 3):
    """Seconds per sweep sample in this process, without any cluster or pool: the fused
    engine's rows (`worker.run_fused`, simulation and `evaluate`) and the CasADi peer's
    (`casadi_peer._run_samples`, the same rows), the same samples, medians of
    interleaved rounds; and `evaluate` alone, which both rows include."""
    from fjr_drake.analysis.evaluate import evaluate

    config = SweepConfig(0, "proposed", Scenario(), Uncertainty.uniform(0.2), engine="fused")
    gain = load_gain(config.scenario)
    ids = list(range(n_samples))
    casadi_peer._init_worker(config.to_json(), "compiled", *peer_tolerance)
    run_fused(config, ids[:2], gain)  # warm-up
    casadi_peer._run_samples(ids[:2])
    sample = simulate(config.sample_scenario(0, draw_factors(config, 0)), gain=gain)
    times: dict = {"fused": [], "casadi": [], "evaluate": []}
    for _ in range(rounds):
        times["fused"].append(_median_time(lambda: run_fused(config, ids, gain), 1)[0])
        times["casadi"].append(_median_time(lambda: casadi_peer._run_samples(ids), 1)[0])
        times["evaluate"].append(_median_time(lambda: evaluate(sample), 1)[0] * n_samples)
    out = {k: statistics.median(v) / n_samples for k, v in times.items()}
    out["ratio"] = out["casadi"] / out["fused"]
    return out


def block_scan(n_samples: int, blocks=(8, 32, 128)) -> dict:
    """Samples per second of the fused engine's worker in this process, by block size
    (simulation and `evaluate`, as a sweep task does), for the same samples."""
    config = SweepConfig(0, "proposed", Scenario(), Uncertainty.uniform(0.2), engine="fused")
    gain = load_gain(config.scenario)
    run_fused(config, [0], gain)  # warm-up
    out = {}
    for block in blocks:
        cfg = SweepConfig(
            0, "proposed", Scenario(), Uncertainty.uniform(0.2), engine="fused", block=block
        )
        start = time.perf_counter()
        run_fused(cfg, list(range(n_samples)), gain)
        out[str(block)] = n_samples / (time.perf_counter() - start)
    return out


def _target(ratio: float, target: float, at_least: bool = False) -> dict:
    met = ratio >= target if at_least else ratio <= target
    return {"ratio": ratio, "target_ratio": target, "at_least": at_least, "met": met}


def run_bench(
    repeats: int = 5,
    include_python: bool = False,
    sweep_samples: int = 1000,
    scipy: bool = True,
    workers: int = 2,
    before: bool = False,
    say=_quiet,
) -> dict:
    """Everything of the module docstring, as one dict of results; `say(message)`
    reports each stage as it starts."""
    scenario = Scenario()
    gain = load_gain(scenario)
    results: dict = {
        "repeats": repeats,
        "scenario": "paper nominal, proposed, 4 s",
        "load_at_start": _load(),
        "cpus": os.cpu_count(),
    }

    say("reference runs: Drake RK5 at accuracy 1e-10, the paper's law and the improved law")
    tight = Scenario(engine="compiled" if compiler() else "python")
    tight.simulator.integration_scheme = "runge_kutta5"
    tight.simulator.accuracy = 1e-10
    reference = simulate(tight, gain=gain)
    e_ref = reference.q - reference.q_desired
    # the improved law (issue 12): its own gain and its own tight reference run
    improved_gain = load_gain(replace(scenario, controller="improved"))
    tight_improved = replace(tight, controller="improved")
    reference_improved = simulate(tight_improved, gain=improved_gain)
    improved = (improved_gain, reference_improved.q - reference_improved.q_desired)

    single = _single_runs(scenario, gain, repeats, include_python, e_ref, improved, say)
    runs, matched = single["runs"], single["matched"]
    results["casadi_tolerance_ladder"] = single["ladder"]
    results["matched_peers"] = matched
    for key, run in runs.items():
        results[key] = run["median_s"]
    results["runs"] = runs
    # each path against the peer at matching accuracy, compiled and interpreted, and (a
    # second row) against the earlier benchmarks' TIGHT peer
    tight = {mode: peer_key(mode, *casadi_peer.TIGHT) for mode in CASADI_MODES}
    ratios: dict = {}
    for key, peers in matched.items():
        ratios[key] = {
            f"to_matched_{mode}": runs[key]["median_s"] / runs[peer["key"]]["median_s"]
            for mode, peer in peers.items()
        }
        for mode, name in tight.items():
            if name in runs:
                ratios[key][f"to_tight_{mode}"] = runs[key]["median_s"] / runs[name]["median_s"]
    results["ratios"] = ratios
    base = runs["casadi_run_s"]["median_s"]  # the earlier benchmarks' 1x (TIGHT, interpreted)
    results["ratios_to_casadi_interpreted"] = {k: v["median_s"] / base for k, v in runs.items()}
    # the default path against pydrake's floor for its own callbacks (studies.floor)
    counters = runs["drake_run_s"]["counters"]
    calls = floor_study.callback_counts(
        counters["steps"], counters["derivative_evaluations"], counters["publishes"]
    )
    empty = runs["pydrake_floor_empty_run_s"]
    results["pydrake_floor"] = floor_study.floor(empty["times_s"], empty["counts"], calls)
    results["drake_run_s_over_floor"] = (
        runs["drake_run_s"]["median_s"] / results["pydrake_floor"]["floor_s"]
    )
    compiled = "compiled" if "compiled" in matched.get("fused_run_s", {}) else "interpreted"
    results["targets"] = {
        "fused_run_s": _target(ratios["fused_run_s"][f"to_matched_{compiled}"], 0.5),
        "drake_run_s_floor": _target(results["drake_run_s_over_floor"], 2.0),
    }
    results["targets"]["fused_run_s"]["peer"] = matched["fused_run_s"][compiled]
    # what the improved law costs against the paper's law, path by path (same rounds)
    results["improved_cost"] = {
        "drake_run_s": runs["improved_drake_run_s"]["median_s"] / runs["drake_run_s"]["median_s"],
        "fused_run_s": runs["improved_fused_run_s"]["median_s"] / runs["fused_run_s"]["median_s"],
    }
    results["fused_counters"] = _fused_counters(Scenario(engine="fused"), gain)
    results["improved_fused_counters"] = _fused_counters(
        Scenario(engine="fused", controller="improved"), improved_gain
    )
    results["load_after_single_runs"] = _load()

    if scipy:
        say("scipy solve_ivp: RK45 and LSODA down a tolerance ladder")
        q_d = np.array([reference_at(scenario.trajectory, ti)[0] for ti in reference.t]).T
        sp = _scipy(scenario, min(repeats, 3), q_d, e_ref)
        results["scipy_methods"] = sp["methods"]
        results["scipy_method"] = sp["best"]
        results["scipy_run_s"] = sp["methods"][sp["best"]]["run_s"]
        results["speedup_vs_scipy"] = results["scipy_run_s"] / results["drake_run_s"]
        results["speedup_fused_vs_scipy"] = results["scipy_run_s"] / results["fused_run_s"]

    if sweep_samples:
        say(
            f"sweeps of {sweep_samples} samples on {workers} workers: fjr sweep, the CasADi "
            f"sweep{', --engine batched' if before else ''}"
        )
        peer = matched["fused_run_s"][compiled]
        sweep = sweep_comparison(
            sweep_samples, workers, before=before, peer_tolerance=(peer["rtol"], peer["atol"])
        )
        say("sweep samples in this process: fused rows against CasADi rows")
        results["sweep_per_sample_s"] = per_sample_costs(
            min(sweep_samples, 128), (peer["rtol"], peer["atol"])
        )
        say("fused engine: throughput by block size")
        results["sweep"] = sweep
        results["sweep_samples_per_s"] = sweep["fjr_sweep"]["samples_per_s"]
        results["casadi_sweep_samples_per_s"] = sweep["casadi"]["samples_per_s"]
        results["targets"]["sweep"] = _target(sweep["ratio"], 1.5, at_least=True)
        results["fused_block_scan_samples_per_s"] = block_scan(min(sweep_samples, 128))

    fast = {
        k: v["error_vs_reference_rad"]
        for k, v in runs.items()
        if not k.startswith(("casadi", "pydrake_floor"))
    }
    peer = {k: v["error_vs_reference_rad"] for k, v in runs.items() if k.startswith("casadi")}
    results["errors_vs_reference_rad"] = {**fast, **peer}
    results["max_error_vs_reference_rad"] = max(fast.values())
    results["max_peer_error_vs_reference_rad"] = max(peer.values())
    results["accuracy_target_rad"] = ACCURACY_TARGET
    results["peer_accuracy_rad"] = PEER_ACCURACY
    results["accuracy_met"] = (
        results["max_error_vs_reference_rad"] <= ACCURACY_TARGET
        and results["max_peer_error_vs_reference_rad"] <= PEER_ACCURACY
    )
    results["load_at_end"] = _load()
    return results


_LABELS = {
    "fused_run_s": "`engine: fused` (the compiled stepper in a discrete update)",
    "fused_continuous_run_s": "fused loop as one continuous system, Drake RK3 (before)",
    "drake_run_s": "default path (modular diagram, compiled equations)",
    "drake_steps_run_s": "modular diagram logged at its steps (opt-in `log='steps'`)",
    "python_run_s": "all-Python modular engine",
    "improved_drake_run_s": "improved law: default path (modular diagram, compiled)",
    "improved_fused_run_s": "improved law: `engine: fused`",
    "pydrake_floor_empty_run_s": "the default path's diagram around empty Python systems",
}


def _label(key: str, run: dict) -> str:
    if "mode" in run:  # a peer
        tol = (
            f"rtol {run['rtol']:g}, atol {run['atol']:g}"
            if run["rtol"] != run["atol"]
            else f"rtol = atol = {run['rtol']:g}"
        )
        what = "with its torque" if run["torque"] else "integration only, no torque"
        return f"CasADi {run['mode']}, CVODES {tol} ({what})"
    return _LABELS.get(key, key)


def headline(results: dict) -> str:
    """One line: the fused engine against the compiled peer at matching accuracy, named."""
    t = results["targets"]["fused_run_s"]
    fused = results["runs"]["fused_run_s"]
    peer = results["runs"][t["peer"]["key"]]
    return (
        f"fused engine {1e3 * fused['median_s']:.2f} ms ({fused['error_vs_reference_rad']:.1e} "
        f"rad from RK5) = {t['ratio']:.2f}x CasADi {peer['mode']} at rtol = atol = "
        f"{peer['rtol']:g} ({1e3 * peer['median_s']:.2f} ms, {peer['error_vs_reference_rad']:.1e}"
        f" rad), the matching tolerance; target <= {t['target_ratio']:g}x: "
        f"{'met' if t['met'] else 'not met'}"
    )


def bench_table(results: dict) -> str:
    """The results as markdown: the headline, the runs, the ratios, the targets."""
    lines = [
        headline(results),
        "",
        f"load average {results['load_at_start']:.2f} at start, "
        f"{results['load_at_end']:.2f} at end ({results['cpus']} CPUs); "
        f"medians of {results['repeats']} interleaved rounds",
        "",
        "| one 4 s run | median | error vs RK5 [rad] |",
        "|---|---|---|",
    ]
    runs = results["runs"]
    for key in sorted(runs, key=lambda k: runs[k]["median_s"]):
        run = runs[key]
        error = run.get("error_vs_reference_rad")
        lines.append(
            f"| {_label(key, run)} | {1e3 * run['median_s']:.2f} ms "
            f"| {'' if error is None else f'{error:.1e}'} |"
        )
    if "scipy_methods" in results:
        for m, v in results["scipy_methods"].items():
            lines.append(
                f"| scipy solve_ivp {m} (rtol {v['rtol']:g}) | {v['run_s']:.2f} s "
                f"| {v['error_vs_reference_rad']:.1e} |"
            )
    lines += [
        "",
        "| path | matching peer (closest error) | / CasADi compiled there | "
        "/ CasADi interpreted there | / CasADi interpreted TIGHT (earlier 1x) |",
        "|---|---|---|---|---|",
    ]
    for key, ratio in results["ratios"].items():
        peers = results["matched_peers"][key]
        tol = ", ".join(f"{mode} {peer['rtol']:g}" for mode, peer in peers.items())
        cells = [
            f"{ratio[name]:.2f}x" if name in ratio else "n/a"
            for name in ("to_matched_compiled", "to_matched_interpreted", "to_tight_interpreted")
        ]
        lines.append(f"| {_LABELS.get(key, key)} | rtol = atol: {tol} | {' | '.join(cells)} |")
    fl = results["pydrake_floor"]
    lines += [
        "",
        f"default path against pydrake's floor for its {fl['calls']:,} Python callbacks: "
        f"{1e3 * fl['floor_s']:.0f} ms ({1e6 * fl['per_call_s']:.2f} us a callback, from the "
        f"empty diagram's {1e3 * fl['empty_median_s']:.0f} ms for {fl['empty_calls']:,}): "
        f"{results['drake_run_s_over_floor']:.2f}x",
    ]
    if "sweep" in results:
        sw = results["sweep"]
        lines += [
            "",
            f"| sweep, {sw['samples']} samples at +-{100 * sw['level']:g} %, "
            f"{sw['workers']} workers | samples/s |",
            "|---|---|",
            f"| `fjr sweep` without --engine ({sw['fjr_sweep']['engine']}, block "
            f"{sw['fjr_sweep']['block']}; Dask start included) "
            f"| {sw['fjr_sweep']['samples_per_s']:.1f} |",
            f"| CasADi {sw['casadi']['mode']} sweep at rtol = atol = {sw['casadi']['rtol']:g} "
            f"(matching), same samples (pool start included) "
            f"| {sw['casadi']['samples_per_s']:.1f} |",
            f"| the same, without the pool's start "
            f"| {sw['casadi']['samples_per_s_without_startup']:.1f} |",
            "",
            f"the rounds' own ratios (each pair back to back): "
            f"{', '.join(f'{r:.2f}' for r in sw['ratio_rounds'])}; median {sw['ratio']:.2f}x "
            f"(the medians' ratio: "
            f"{sw['fjr_sweep']['samples_per_s'] / sw['casadi']['samples_per_s']:.2f}x)",
        ]
        if "batched" in sw:
            lines.append(
                f"| `fjr sweep --engine batched` (before), same samples "
                f"| {sw['batched']['samples_per_s']:.1f} |"
            )
        per = results.get("sweep_per_sample_s")
        if per:
            lines += [
                "",
                f"per sample in one process, no cluster: fused rows {1e3 * per['fused']:.2f} ms, "
                f"CasADi rows {1e3 * per['casadi']:.2f} ms ({per['ratio']:.2f}x), of which "
                f"`evaluate` {1e3 * per['evaluate']:.2f} ms in both",
            ]
    if "improved_cost" in results:
        cost = results["improved_cost"]
        fc, ic = results["fused_counters"], results["improved_fused_counters"]
        lines += [
            "",
            f"improved law against the paper's law, same rounds: default path "
            f"{cost['drake_run_s']:.2f}x, fused {cost['fused_run_s']:.2f}x; fused steps "
            f"{ic['steps']} ({ic['integrator']}) vs {fc['steps']} ({fc['integrator']}), "
            f"evaluations {ic['evals']} vs {fc['evals']} (the improved law's errors are "
            "against its own RK5 reference)",
        ]
    what = {
        "fused_run_s": "fused engine / CasADi compiled at matching accuracy",
        "drake_run_s_floor": "default path / its pydrake floor",
        "sweep": "`fjr sweep` / CasADi sweep at matching accuracy (median of the rounds)",
    }
    lines += ["", "| target | measured | met |", "|---|---|---|"]
    for key, t in results["targets"].items():
        sign = ">=" if t["at_least"] else "<="
        target = f"{what[key]} {sign} {t['target_ratio']:g}"
        lines.append(f"| {target} | {t['ratio']:.2f}x | {t['met']} |")
    lines.append(
        f"| fast paths within {ACCURACY_TARGET:g} rad, peer within {PEER_ACCURACY:g} rad "
        f"| {results['max_error_vs_reference_rad']:.1e}, "
        f"{results['max_peer_error_vs_reference_rad']:.1e} | {results['accuracy_met']} |"
    )
    return "\n".join(lines)
