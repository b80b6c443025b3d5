"""The `fjr` command line: all argparse and printing, over the package's functions.

Each command is an `_add_X` (its parser) and a `_cmd_X` (what it runs and
prints). Errors are turned into one line and an exit status in `main`, in
one place; the functions below raise.
"""

from __future__ import annotations

import argparse
import sys

from fjr_drake.errors import DesignError, SweepClusterError

__all__ = ["CURVE_SAMPLES", "build_parser", "curve_samples", "main"]


def _add_lmi(sub) -> None:
    p = sub.add_parser(
        "lmi", help="solve the vertex LMIs (19) and write the certified design as JSON"
    )
    p.add_argument("--scenario", help="YAML file with a `design:` section (optional)")
    p.add_argument("--gamma", type=float, help="override the design's gamma")
    p.add_argument("--solver", choices=["clarabel", "scs", "csdp"], help="override the solver")
    p.add_argument(
        "--backend",
        choices=["drake", "cvxpy"],
        default="drake",
        help="formulate the SDPs in Drake's MathematicalProgram (default) or in cvxpy",
    )
    p.add_argument("--out", required=True, help="path of the JSON file to write")
    p.set_defaults(func=_cmd_lmi)


def _cmd_lmi(args) -> int:
    import dataclasses
    import time

    from fjr_drake.design.sdp import solve_design
    from fjr_drake.design.spec import DesignSpec, load_design_spec

    start = time.perf_counter()
    spec = load_design_spec(args.scenario) if args.scenario else DesignSpec()
    changes: dict = {}
    if args.gamma is not None:
        changes.update(gamma=float(args.gamma), rule="max_lambda_min")
    if args.solver:
        changes["solver"] = args.solver
    if changes:
        spec = dataclasses.replace(spec, **changes)
    try:
        design = solve_design(spec, args.backend)
    except DesignError as exc:
        print(f"fjr lmi: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    out = design.save(args.out)
    print(design.summary())
    print(f"wrote {out} ({time.perf_counter() - start:.2f} s)")
    return 0


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="simulate one scenario (YAML) and write its logs and metrics")
    p.add_argument("--scenario", required=True, help="scenario YAML file (see scenarios/)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--html", action="store_true", help="also write the Meshcat animation, OUT/animation.html"
    )
    p.set_defaults(func=_cmd_run)


def _cmd_run(args) -> int:
    import json
    from pathlib import Path

    from fjr_drake.analysis.evaluate import evaluate
    from fjr_drake.output.jsonio import jsonable
    from fjr_drake.scenario.scenario import dump_scenario, load_scenario
    from fjr_drake.sim.simulate import simulate
    from fjr_drake.studies.paper import write_block_diagram

    scenario = load_scenario(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = simulate(scenario)
    path = result.save_npz(out / "runs" / f"{scenario.label}.npz")
    row = evaluate(result)
    (out / "metrics.json").write_text(json.dumps(jsonable([row]), indent=2))
    (out / "scenario.yaml").write_text(dump_scenario(scenario))
    write_block_diagram(scenario, out)
    status = "ok" if result.ok else f"FAILED ({result.error})"
    print(f"{scenario.label}: {status}, {result.wall_s:.1f} s wall, log {path}")
    if args.html:
        from fjr_drake.output.animation import write_animation

        print(f"  animation {write_animation(path, out / 'animation.html')}")
    for key in (
        "rms_error",
        "peak_error_disturbance",
        "recovery_time",
        "oscillations",
        "peak_torque",
    ):
        print(f"  {key:24s} {row[key]}")
    return 0 if result.ok else 1


def _add_paper(sub) -> None:
    p = sub.add_parser("paper", help="the paper's experiment: 2 controllers x 5 plants, figures")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--scenario", help="optional base scenario YAML (default: the paper's)")
    p.add_argument(
        "--html",
        action="store_true",
        help="also write the Meshcat animation of the nominal proposed run, OUT/animation.html",
    )
    p.set_defaults(func=_cmd_paper)


def _cmd_paper(args) -> int:
    import time

    from fjr_drake.scenario.scenario import load_scenario
    from fjr_drake.studies.paper import run_paper

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    start = time.perf_counter()
    base = load_scenario(args.scenario) if args.scenario else None
    rows = run_paper(args.out, base=base, workers=args.workers)
    elapsed = time.perf_counter() - start
    print(f"wrote {args.out}/metrics.md, metrics.json, fig1..fig4, runs/ in {elapsed:.0f} s")
    if args.html:
        from pathlib import Path

        from fjr_drake.output.animation import write_animation

        out = Path(args.out)
        html = write_animation(out / "runs" / "proposed_nominal.npz", out / "animation.html")
        print(f"wrote {html} (the nominal proposed run)")
    for row in rows:
        if "targets_met" in row:
            verdict = "targets met" if row["targets_met"] else "; ".join(row["target_failures"])
            print(f"  {row['label']:28s} {verdict}")
    return 0


def _add_rates(sub) -> None:
    from fjr_drake.studies.rates import RATES_HZ

    p = sub.add_parser(
        "rates",
        help="control-rate study: sampled-data controllers with realistic sensors, 5 plants",
        description="Both controllers as sampled-data controllers with a realistic encoder and "
        "sensor noise, on the nominal and +-20 %% plants, at several control rates. Writes "
        "OUT/rates.json, rates.md, rates.png and runs/; prints the slowest stable rate.",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--rates",
        default=",".join(f"{r:g}" for r in RATES_HZ),
        help="comma-separated control rates in Hz (default %(default)s)",
    )
    p.add_argument("--cases", help="comma-separated plants (default: all five paper cases)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--scenario", help="optional base scenario YAML (e.g. a torque limit)")
    p.set_defaults(func=_cmd_rates)


def _cmd_rates(args) -> int:
    import time

    from fjr_drake.scenario.scenario import PAPER_CASES, load_scenario
    from fjr_drake.studies.rates import run_rates

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    try:
        rates = [float(r) for r in args.rates.split(",") if r.strip()]
    except ValueError:
        raise ValueError(f"--rates must be comma-separated numbers, got {args.rates!r}") from None
    rates = [int(r) if r.is_integer() else r for r in rates]
    if not rates or len(set(rates)) != len(rates):
        raise ValueError(f"--rates must list distinct rates, got {args.rates!r}")
    cases = tuple(PAPER_CASES) if not args.cases else tuple(args.cases.split(","))
    start = time.perf_counter()
    base = load_scenario(args.scenario) if args.scenario else None
    summary = run_rates(args.out, base=base, rates=rates, cases=cases, workers=args.workers)
    elapsed = time.perf_counter() - start
    print(f"wrote {args.out}/rates.json, rates.md, rates.png, runs/ in {elapsed:.0f} s")
    for controller, rate in summary["slowest_stable_hz"].items():
        met = summary["slowest_targets_met_hz"][controller]
        print(
            f"  {controller:9s} slowest stable rate: {'none' if rate is None else f'{rate:g} Hz'};"
            f" meeting the targets: {'none' if met is None else f'{met:g} Hz'}"
        )
    return 0


def _add_sweep_source(p, curve: bool = False) -> None:
    """Options shared by `fjr sweep` and `fjr sweep curve`.

    On the `curve` subparser the defaults are SUPPRESS, so that an option given
    before the subcommand (`fjr sweep --seed 5 curve ...`) is not overwritten
    by the subparser's default; the parser's own defaults then apply.
    """
    keep = {"default": argparse.SUPPRESS} if curve else {}
    p.add_argument(
        "--samples",
        type=int,
        help="samples N per level (default 50)" if curve else "number of samples N",
        **keep,
    )
    p.add_argument("--seed", type=int, help="master seed (default 0)", **(keep or {"default": 0}))
    p.add_argument(
        "--scenario", help="base scenario YAML (nominal plant; e.g. a short horizon)", **keep
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        help="local Dask cluster of W worker processes (default: one per CPU); 0: this process",
        **keep,
    )
    where.add_argument("--scheduler", help="existing Dask scheduler, e.g. tcp://HOST:8786", **keep)
    p.add_argument("--no-progress", action="store_true", help="no progress bar", **keep)


CURVE_SAMPLES = 50


def curve_samples(args) -> int:
    """`--samples` of `fjr sweep curve` (given before or after `curve`), default 50."""
    return CURVE_SAMPLES if args.samples is None else args.samples


def _add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="Monte Carlo robustness sweep over uncertain plants (Dask, SQLite, resumable)",
        description="Run N samples of the plant drawn from an uncertainty model, store one row "
        "per sample in an SQLite DB; re-running the same command resumes. Subcommands: "
        "report, curve, replay.",
    )
    _add_sweep_source(p)
    p.add_argument("--db", help="SQLite file of the sweep (created, or resumed)")
    p.add_argument(
        "--controller",
        choices=["proposed", "paper_robust", "ce", "baseline"],
        default="proposed",
        help="the controller of every sample (default proposed)",
    )
    model = p.add_mutually_exclusive_group()
    model.add_argument(
        "--uncertainty", help="uncertainty model YAML (scenarios/uncertainty_20.yaml)"
    )
    model.add_argument(
        "--level", type=float, help="every factor uniform within +-LEVEL (default 0.2)"
    )
    p.add_argument(
        "--chunk-size",
        type=int,
        help="samples per Dask task (default: adaptive; ignored by --engine batched, "
        "whose task is one block)",
    )
    p.add_argument(
        "--engine",
        choices=["fused", "drake", "batched"],
        help="fused: a task's samples advance together in the compiled stepped engine, each "
        "with its own steps (the default of a new sweep; an existing DB resumes with its own "
        "engine); drake: each sample through RandomSimulation; batched: fixed blocks of "
        "--block samples as one continuous system (same parameters in all three)",
    )
    p.add_argument(
        "--block",
        type=int,
        help="batched: samples per block (64, part of the sweep); fused: at most this many "
        "samples per simulation (32; changes no number)",
    )
    p.set_defaults(func=_cmd_sweep)
    verbs = p.add_subparsers(dest="sweep_command", required=False, metavar="{report,curve,replay}")

    r = verbs.add_parser("report", help="markdown summary, quantiles, worst samples, plots")
    r.add_argument("--db", required=True, help="sweep DB")
    r.add_argument("--out", required=True, help="output directory")
    r.set_defaults(func=_cmd_sweep_report)

    c = verbs.add_parser(
        "curve", help="success rate against the uncertainty level, both controllers"
    )
    _add_sweep_source(c, curve=True)
    c.add_argument("--levels", default="0.1,0.2,0.3,0.4,0.5", help="comma-separated +-levels")
    c.add_argument("--out", required=True, help="directory of the per-level DBs and the plot")
    c.set_defaults(func=_cmd_sweep_curve)

    k = verbs.add_parser("replay", help="re-run one sample; writes the same files as `fjr run`")
    k.add_argument("--db", required=True, help="sweep DB")
    k.add_argument("--sample", type=int, required=True, help="sample id K")
    k.add_argument("--out", required=True, help="output directory")
    k.set_defaults(func=_cmd_sweep_replay)


def _cmd_sweep_scenario(args):
    from fjr_drake.scenario.scenario import Scenario, load_scenario

    return load_scenario(args.scenario) if args.scenario else Scenario()


def _cmd_sweep(args) -> int:
    from fjr_drake.scenario.uncertainty import Uncertainty, load_uncertainty
    from fjr_drake.studies.sweep import report as sweep_report
    from fjr_drake.studies.sweep.config import SweepConfig, resume_options
    from fjr_drake.studies.sweep.driver import run_sweep
    from fjr_drake.studies.sweep.local import forked_local_workers

    if args.samples is None or args.db is None:
        raise ValueError("--samples and --db are required (or a subcommand: report, curve, replay)")
    if args.uncertainty:
        uncertainty = load_uncertainty(args.uncertainty)
    else:
        uncertainty = Uncertainty.uniform(0.2 if args.level is None else args.level)
    scenario = _cmd_sweep_scenario(args)
    engine, block = resume_options(args.db, args.engine, args.block, scenario)
    config = SweepConfig(
        args.seed,
        args.controller,
        scenario,
        uncertainty,
        engine=engine,
        block=block,
    )
    try:
        with forked_local_workers():
            done = run_sweep(
                args.db,
                args.samples,
                config,
                workers=args.workers,
                scheduler=args.scheduler,
                chunk_size=args.chunk_size,
                progress=not args.no_progress,
            )
    except KeyboardInterrupt:
        print(f"interrupted: finished samples are in {args.db}; re-run to resume", file=sys.stderr)
        return 130
    except SweepClusterError as exc:
        print(f"fjr sweep: error: {exc}", file=sys.stderr)
        return 1
    where = args.scheduler or (f"{done.workers} workers" if done.workers else "this process")
    if done.ran:
        print(
            f"{args.db}: {done.ran} samples run ({done.failed} failed runs) in {done.wall_s:.1f} s,"
            f" {done.rate:.3f} samples/s on {where}; {done.skipped} were already done"
        )
    else:
        print(f"{args.db}: all {done.samples} samples were already done")
    _, _, rows = sweep_report.load_sweep(args.db)
    summary = sweep_report.summarize(rows)
    print(f"success: {sweep_report.rate_text(summary)}  [{config.uncertainty.describe()}]")
    return 0


def _cmd_sweep_report(args) -> int:
    from fjr_drake.studies.sweep import report as sweep_report

    summary = sweep_report.write_report(args.db, args.out)
    print(f"wrote {args.out}/summary.md, summary.json, metrics_hist.png, metrics_vs_params.png")
    print(f"success: {sweep_report.rate_text(summary)}")
    return 0


def _cmd_sweep_curve(args) -> int:
    from fjr_drake.studies.sweep import report as sweep_report
    from fjr_drake.studies.sweep.curve import CURVE_CONTROLLERS, parse_levels, run_curve
    from fjr_drake.studies.sweep.local import forked_local_workers

    levels = parse_levels(args.levels)
    try:
        with forked_local_workers():
            summaries = run_curve(
                args.out,
                levels,
                curve_samples(args),
                seed=args.seed,
                scenario=_cmd_sweep_scenario(args),
                workers=args.workers,
                scheduler=args.scheduler,
                progress=not args.no_progress,
                engine=getattr(args, "engine", None),  # `fjr sweep --engine E curve ...`
            )
    except KeyboardInterrupt:
        print(f"interrupted: finished samples are in {args.out}/*.db; re-run to resume")
        return 130
    except SweepClusterError as exc:
        print(f"fjr sweep curve: error: {exc}", file=sys.stderr)
        return 1
    ran = sum(s.ran for s in summaries)
    wall = sum(s.wall_s for s in summaries)
    points = sweep_report.write_curve(args.out, levels, CURVE_CONTROLLERS)
    print(
        f"wrote {args.out}/robustness_curve.png, curve.md, curve.json ({ran} samples run, "
        f"{ran / wall if wall else 0:.3f} samples/s)"
    )
    for p in points:
        lo, hi = p["wilson95"]
        print(
            f"  {p['controller']:9s} +-{100 * p['level']:4.0f} %: {100 * p['success_rate']:5.1f} % "
            f"[{100 * lo:.1f}, {100 * hi:.1f}] of {p['samples']}"
        )
    return 0


def _cmd_sweep_replay(args) -> int:
    import json
    from pathlib import Path

    from fjr_drake.scenario.scenario import dump_scenario
    from fjr_drake.studies.sweep.replay import replay_differences, replay_scenario

    scenario, stored = replay_scenario(args.db, args.sample)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "scenario.yaml"
    path.write_text(dump_scenario(scenario))
    # Sample K is an ordinary scenario (the base run with its plant factors): run it as `fjr run`.
    _cmd_run(argparse.Namespace(scenario=str(path), out=str(out), html=False))
    if stored is None:
        print(f"sample {args.sample} is not in {args.db} yet: nothing to compare")
        return 0
    row = json.loads((out / "metrics.json").read_text())[0]
    diffs = replay_differences(stored, row)
    if diffs:
        print(f"replay differs from the stored sample: {'; '.join(diffs)}", file=sys.stderr)
        return 1
    print(f"replay of sample {args.sample} matches the stored row exactly")
    return 0


def _add_bench(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="time the closed loop side by side: the Drake paths, CasADi/CVODES, scipy",
    )
    p.add_argument("--json", help="write the results as JSON to this path")
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds per path (median)")
    p.add_argument(
        "--samples", type=int, default=1000, help="sweep samples (0: no sweep comparison)"
    )
    p.add_argument("--workers", type=int, default=2, help="workers of both sweeps (2)")
    p.add_argument("--python", action="store_true", help="also time the all-Python engine")
    p.add_argument("--no-scipy", action="store_true", help="skip scipy's solve_ivp")
    p.add_argument(
        "--before", action="store_true", help="also sweep with --engine batched (the old path)"
    )
    p.set_defaults(func=_cmd_bench)


def _cmd_bench(args) -> int:
    import json
    from pathlib import Path

    from fjr_drake.studies.bench import bench_table, run_bench

    if args.repeats < 1 or args.samples < 0 or args.workers < 1:
        raise ValueError("--repeats and --workers must be >= 1 and --samples >= 0")
    results = run_bench(
        repeats=args.repeats,
        include_python=args.python,
        sweep_samples=args.samples,
        scipy=not args.no_scipy,
        workers=args.workers,
        before=args.before,
    )
    print(bench_table(results))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fjr", description="Robust backstepping H-infinity control of a flexible-joint arm."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_run(sub)
    _add_paper(sub)
    _add_rates(sub)
    _add_lmi(sub)
    _add_sweep(sub)
    _add_bench(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"fjr {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
