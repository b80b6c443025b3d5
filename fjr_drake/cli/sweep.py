"""`fjr sweep` and its subcommands report, curve and replay: Monte Carlo sweeps."""

from __future__ import annotations

import argparse
import sys

from fjr_drake.cli.common import CONTROLLER_HELP, load_scenario, out_dir
from fjr_drake.cli.run import apply_overrides
from fjr_drake.cli.run import command as run_command

__all__ = [
    "CURVE_SAMPLES",
    "WORKER_TIMEOUT_S",
    "add_parser",
    "command",
    "curve",
    "curve_samples",
    "replay",
    "report",
]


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
        help="samples N per level (default: 50)" if curve else "number of samples N (0 to N-1)",
        **keep,
    )
    p.add_argument("--seed", type=int, help="master seed (default: 0)", **(keep or {"default": 0}))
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
    where.add_argument(
        "--scheduler",
        help="existing Dask scheduler, e.g. tls://HOST:8786 (with --tls-ca-file, --tls-cert, "
        "--tls-key)",
        **keep,
    )
    p.add_argument(
        "--worker-timeout",
        type=float,
        help=f"end with an error when the cluster has had no worker for S seconds "
        f"(default: {WORKER_TIMEOUT_S:g})",
        metavar="S",
        **(keep or {"default": WORKER_TIMEOUT_S}),
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar", **keep)
    p.add_argument(
        "--insecure",
        action="store_true",
        help="no TLS: the local cluster on plain TCP, and allow a plain tcp:// --scheduler "
        "off this machine (anyone who reaches a plain cluster can run code in it)",
        **keep,
    )
    for flag, what in (
        ("--tls-ca-file", "CA certificate of a tls:// --scheduler's cluster"),
        ("--tls-cert", "this client's certificate for a tls:// --scheduler"),
        ("--tls-key", "this client's private key for a tls:// --scheduler"),
    ):
        p.add_argument(flag, metavar="FILE", help=f"{what} (default: Dask's configuration)", **keep)


CURVE_SAMPLES = 50
#: `--worker-timeout` (the driver's WORKER_TIMEOUT_S, not imported here to keep `fjr` light).
WORKER_TIMEOUT_S = 120.0


def curve_samples(args) -> int:
    """`--samples` of `fjr sweep curve` (given before or after `curve`), default 50."""
    return CURVE_SAMPLES if args.samples is None else args.samples


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="Monte Carlo robustness sweep over uncertain plants (Dask, SQLite, resumable)",
        description="Run N samples of the plant drawn from an uncertainty model, store one row "
        "per sample in an SQLite DB; re-running the same command resumes, and several "
        "drivers on one DB share the work. Subcommands: report, curve, replay.",
    )
    _add_sweep_source(p)
    p.add_argument("--db", help="SQLite file of the sweep (created, or resumed)")
    p.add_argument(
        "--controller",
        choices=["proposed", "paper_robust", "ce", "baseline", "improved"],
        default="proposed",
        help=f"the controller of every sample: {CONTROLLER_HELP}",
    )
    model = p.add_mutually_exclusive_group()
    model.add_argument(
        "--uncertainty", help="uncertainty model YAML (scenarios/uncertainty_20.yaml)"
    )
    model.add_argument(
        "--level", type=float, help="every factor uniform within +-LEVEL (default: 0.2)"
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
    p.add_argument(
        "--retry-failed",
        action="store_true",
        help="also run again the samples stored as failed (a `lost` sample is always run again)",
    )
    p.set_defaults(func=command)
    verbs = p.add_subparsers(dest="sweep_command", required=False, metavar="{report,curve,replay}")
    # --db may come before the subcommand (`fjr sweep --db X replay ...`): SUPPRESS keeps it.
    db = {"default": argparse.SUPPRESS, "help": "sweep DB (before or after the subcommand)"}

    r = verbs.add_parser(
        "report",
        help="markdown summary, quantiles, worst samples, plots",
        description="Summarise a sweep DB: OUT/summary.md and summary.json (the success rate "
        "with its 95 % Wilson interval, why samples failed, metric quantiles, the worst "
        "samples), metrics_hist.png and metrics_vs_params.png.",
    )
    r.add_argument("--db", **db)
    r.add_argument("--out", required=True, help="output directory")
    r.set_defaults(func=report)

    c = verbs.add_parser(
        "curve",
        help="success rate against the uncertainty level: the paper's law, the baseline and "
        "the improved law",
        description="One sweep per controller (the paper's law, the baseline, the improved "
        "law) and level (every factor uniform within +-level), each its own resumable DB "
        "in OUT; writes OUT/robustness_curve.png, curve.md and curve.json (success rates "
        "with 95 % Wilson intervals).",
    )
    _add_sweep_source(c, curve=True)
    c.add_argument("--levels", default="0.1,0.2,0.3,0.4,0.5", help="comma-separated +-levels")
    c.add_argument("--out", required=True, help="directory of the per-level DBs and the plot")
    c.set_defaults(func=curve)

    k = verbs.add_parser(
        "replay",
        help="re-run one sample; writes the same files as `fjr run`",
        description="Re-run sample K of a sweep DB as an ordinary scenario (its plant drawn "
        "again from its seed), write the files of `fjr run` (OUT/scenario.yaml runs it "
        "again) and compare the metrics with the stored row. Exit status 1 if they differ, "
        "2 if the DB has no such sample.",
    )
    k.add_argument("--db", **db)
    k.add_argument("--sample", type=int, required=True, help="sample id K")
    k.add_argument("--out", required=True, help="output directory")
    k.set_defaults(func=replay)


def _sweep_db(args) -> str:
    if not getattr(args, "db", None):
        raise ValueError(f"--db is required for `fjr sweep {args.sweep_command}`")
    return args.db


def _cmd_sweep_scenario(args, controller: str):
    """The base scenario, resolved for `controller` (on an arm other than the paper's its
    design is computed or read from the cache, and for `improved` its period rule's design
    too; paper_robust is refused there in one line)."""
    from fjr_drake.scenario.scenario import Scenario

    if not args.scenario:
        return Scenario()
    return load_scenario(args.scenario, adjust=lambda sc: apply_overrides(sc, controller))[0]


def _uncertainty_arm(scenario, arm, path):
    """The sweep's scenario on the uncertainty file's arm (constants and design by the
    rules, as for a scenario file that gives none); the same arm twice is accepted."""
    from dataclasses import replace

    from fjr_drake.scenario.scenario import TUNED_CONSTANTS, Scenario
    from fjr_drake.sim.arm import arm_summary, resolve_scenario

    mine = replace(scenario.arm, extracted=[])
    if not mine.is_empty:
        if mine.to_mapping() != arm.to_mapping():
            raise ValueError(
                f"{path}: its arm: differs from the scenario's; give the arm in one of them"
            )
        return scenario
    if scenario.design.file or scenario.design.overrides or scenario.by_rule:
        raise ValueError(f"{path}: arm: with a scenario that names a design; give arm: there")
    # the scenario's constants are the defaults (Scenario()) unless it set them
    given = {
        name
        for name in TUNED_CONSTANTS
        if getattr(getattr(scenario, name.split(".")[0]), name.split(".")[1])
        != getattr(getattr(Scenario(), name.split(".")[0]), name.split(".")[1])
    }
    by_rule = [name for name in TUNED_CONSTANTS if name not in given]
    record: dict = {}
    resolved = resolve_scenario(replace(scenario, arm=arm, by_rule=by_rule), print, record)
    print(arm_summary(record))
    return resolved


def _access(args):
    """The cluster's authentication from --insecure and --tls-* (given before or after
    `curve`)."""
    from fjr_drake.studies.sweep.driver import ClusterAccess

    return ClusterAccess(
        insecure=bool(getattr(args, "insecure", False)),
        ca_file=getattr(args, "tls_ca_file", None),
        cert=getattr(args, "tls_cert", None),
        key=getattr(args, "tls_key", None),
    )


def command(args) -> int:
    from fjr_drake.errors import SweepClusterError
    from fjr_drake.scenario.uncertainty import Uncertainty, load_uncertainty
    from fjr_drake.studies.sweep import report as sweep_report
    from fjr_drake.studies.sweep.config import SweepConfig
    from fjr_drake.studies.sweep.driver import run_sweep
    from fjr_drake.studies.sweep.local import forked_local_workers
    from fjr_drake.studies.sweep.store import resume_options, resume_stepper

    if args.samples is None or args.db is None:
        raise ValueError("--samples and --db are required (or a subcommand: report, curve, replay)")
    if args.uncertainty:
        uncertainty = load_uncertainty(args.uncertainty)
    else:
        uncertainty = Uncertainty.uniform(0.2 if args.level is None else args.level)
    scenario = _cmd_sweep_scenario(args, args.controller)
    if not uncertainty.arm.is_empty:
        scenario = _uncertainty_arm(scenario, uncertainty.arm, args.uncertainty)
    engine, block = resume_options(args.db, args.engine, args.block, scenario)
    config = SweepConfig(
        args.seed,
        args.controller,
        scenario,
        uncertainty,
        engine=engine,
        block=block,
        stepper=resume_stepper(args.db, engine, args.controller, scenario),
    )
    args.interrupted = f"finished samples are in {args.db}; re-run to resume"
    with forked_local_workers():
        done = run_sweep(
            args.db,
            args.samples,
            config,
            workers=args.workers,
            scheduler=args.scheduler,
            chunk_size=args.chunk_size,
            progress=not args.no_progress,
            retry_failed=args.retry_failed,
            worker_timeout=args.worker_timeout,
            access=_access(args),
        )
    where = args.scheduler or (f"{done.workers} workers" if done.workers else "this process")
    others = f", {done.by_others} by other drivers" if done.by_others else ""
    _, _, rows = sweep_report.load_sweep(args.db)
    # this command's samples, 0..N-1: the DB may hold more (an earlier, larger --samples)
    asked = [row for row in rows if row["sample_id"] < args.samples]
    more = len(rows) - len(asked)
    held = f" (the DB holds {len(rows)}: `fjr sweep report` summarises them all)" if more else ""
    if done.ran or done.lost or done.by_others:
        print(
            f"{args.db}: {done.ran} samples run ({done.failed} failed runs) in {done.wall_s:.1f} s,"
            f" {done.rate:.3f} samples/s on {where}{others}; {done.skipped} were already done"
        )
    else:
        print(f"{args.db}: all {args.samples} samples were already done{held}")
        held = ""
    summary = sweep_report.summarize(asked, sweep_report.arm_scale(config))
    print(
        f"success of samples 0 to {args.samples - 1}: {sweep_report.rate_text(summary)}  "
        f"[{config.uncertainty.describe()}]{held}"
    )
    if done.lost:
        raise SweepClusterError(
            f"{done.lost} samples were lost: their Dask workers kept dying under them (killed "
            "from outside, out of memory, or crashed by the sample); they are stored as `lost`, "
            "not as results. Re-run the same command to run them"
        )
    return 0


def report(args) -> int:
    from fjr_drake.studies.sweep import report as sweep_report

    db = _sweep_db(args)
    out = out_dir(args.out)
    summary = sweep_report.write_report(db, out)
    print(f"wrote {args.out}/summary.md, summary.json, metrics_hist.png, metrics_vs_params.png")
    print(f"success: {sweep_report.rate_text(summary)}")
    if summary["lost"]:
        print(f"  {summary['lost']} samples are lost (not counted): re-run the sweep to run them")
    return 0


def curve(args) -> int:
    from fjr_drake.studies.sweep import report as sweep_report
    from fjr_drake.studies.sweep.curve import CURVE_CONTROLLERS, parse_levels, run_curve
    from fjr_drake.studies.sweep.local import forked_local_workers

    levels = parse_levels(args.levels)
    # the improved law's design is resolved too (the other controllers ignore it)
    scenario = _cmd_sweep_scenario(args, "improved")
    out_dir(args.out)
    args.interrupted = f"finished samples are in {args.out}/*.db; re-run to resume"
    with forked_local_workers():
        summaries = run_curve(
            args.out,
            levels,
            curve_samples(args),
            seed=args.seed,
            scenario=scenario,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=not args.no_progress,
            worker_timeout=args.worker_timeout,
            engine=getattr(args, "engine", None),  # `fjr sweep --engine E curve ...`
            access=_access(args),
        )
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
    lost = sum(s.lost for s in summaries)
    if lost:
        from fjr_drake.errors import SweepClusterError

        raise SweepClusterError(
            f"{lost} samples were lost to dying Dask workers (stored as `lost`, not counted); "
            "re-run the same command to run them"
        )
    return 0


def replay(args) -> int:
    import json

    from fjr_drake.scenario.scenario import dump_scenario
    from fjr_drake.studies.sweep.replay import replay_differences, replay_scenario

    db = _sweep_db(args)
    scenario, stored, engine = replay_scenario(db, args.sample)  # refuses a sample not in db
    out = out_dir(args.out)
    path = out / "scenario.yaml"
    path.write_text(dump_scenario(scenario))
    # Sample K is an ordinary scenario (the base run with its plant factors): run it as `fjr run`.
    run_command(argparse.Namespace(scenario=str(path), out=str(out), html=False, sil=None))
    if stored["status"] == "lost":
        print(f"sample {args.sample} is lost in {db} (no stored result): nothing to compare")
        return 0
    row = json.loads((out / "metrics.json").read_text())[0]
    from fjr_drake.studies.sweep.config import REPLAY_TOLERANCE

    diffs = replay_differences(stored, row, engine)
    # the engines whose rows replay bit for bit have no tolerance (drake and fused)
    how = (
        "exactly" if REPLAY_TOLERANCE[engine] is None else f"within the {engine} engine's tolerance"
    )
    if diffs:
        print(f"replay differs from the stored sample ({how}): {'; '.join(diffs)}", file=sys.stderr)
        return 1
    print(f"replay of sample {args.sample} matches the stored row {how}")
    return 0
