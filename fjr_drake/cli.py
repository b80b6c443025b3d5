"""The `fjr` command line: all argparse and printing, over the package's functions.

Each command is an `_add_X` (its parser) and a `_cmd_X` (what it runs and
prints). Errors are turned into one line and an exit status in `main`, in
one place; the functions below raise. The rule: an error of the input or of
the environment (`ERRORS`: a ValueError, an OSError, a YAML error, or one of
the package's own, `fjr_drake.errors`) prints `fjr COMMAND: error: ONE LINE`
and exits 2; any other exception is a bug, printed on one line too, exit 1;
`fjr --debug ...` shows the traceback instead. Ctrl-C (or SIGTERM) exits 130.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fjr_drake.errors import FjrError, one_line

__all__ = ["CURVE_SAMPLES", "ERRORS", "build_parser", "curve_samples", "main"]


def _errors() -> tuple[type[BaseException], ...]:
    import yaml

    return (FjrError, ValueError, OSError, yaml.YAMLError)


#: The kinds of error that `main` reports in one line with exit status 2.
ERRORS = _errors()


def _out_dir(path: str, option: str = "--out") -> Path:
    """The output directory `path`, made if missing; one-line errors if it cannot be."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option} {out} is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{option} {out}: cannot create the directory ({exc.strerror})") from None
    import os

    if not os.access(out, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {out}: the directory is not writable")
    return out


def _out_file(path: str, option: str = "--out") -> Path:
    """The output file `path`: not a directory; its directory made if missing."""
    out = Path(path)
    if out.is_dir():
        raise ValueError(f"{option} {out} is a directory, not a file")
    _out_dir(str(out.parent), f"{option} {out}: its directory")
    return out


def _load_scenario(path: str, say=print):
    """(scenario, record): the file loaded and its arm resolved (`sim.arm.resolve_scenario`:
    a model file's parameters, the tuned constants, the arm's cached design), with what
    the arm brought printed; the paper's arm comes back as it is (record {})."""
    from fjr_drake.errors import InputFileError, one_line
    from fjr_drake.scenario.scenario import load_scenario
    from fjr_drake.sim.arm import arm_summary, resolve_scenario

    scenario = load_scenario(path)
    record: dict = {}
    try:
        resolved = resolve_scenario(scenario, progress=say, record=record)
    except ValueError as exc:
        raise InputFileError(f"{path}: {one_line(exc)}") from None
    if record:
        say(arm_summary(record))
    return resolved, record


def _arm_controllers(base, controllers: tuple, given: str, default: tuple) -> tuple:
    """`controllers` without the improved law when the base scenario's arm is not the
    paper's (its gain comes from the paper arm's period rule); asked for by name, refused."""
    if base is None or base.is_paper_arm or "improved" not in controllers:
        return controllers
    if given != ",".join(default):
        raise ValueError(
            "--controllers: 'improved' designs its gain for the paper's arm only; leave it "
            "out with the scenario's arm"
        )
    print("  (the improved law is for the paper's arm only: left out)")
    return tuple(c for c in controllers if c != "improved")


def _add_lmi(sub) -> None:
    p = sub.add_parser(
        "lmi", help="solve the vertex LMIs (19) and write the certified design as JSON"
    )
    p.add_argument("--scenario", help="YAML file with a `design:` section (optional)")
    p.add_argument(
        "--arm",
        help="a scenario YAML with an `arm:` (e.g. scenarios/acrobot_flexible.yaml): design "
        "for that arm; without --scenario, by the tuning rules (d, h, gamma) and the bounds "
        "from its trajectory and disturbance, the design `fjr run` uses (cached)",
    )
    p.add_argument("--gamma", type=float, help="override the design's gamma")
    p.add_argument("--solver", choices=["clarabel", "scs", "csdp"], help="override the solver")
    p.add_argument(
        "--backend",
        choices=["drake", "cvxpy"],
        default="drake",
        help="formulate the SDPs in Drake's MathematicalProgram (default) or in cvxpy",
    )
    p.add_argument(
        "--period",
        type=float,
        help="design for this sampling period T in s: the improved law's period rule (the "
        "rule a scenario's realism.control_period goes through; 0: continuous, designed for "
        "1 kHz); prints the law's numbers for T",
    )
    p.add_argument(
        "--rule",
        choices=["compress", "rate_bound"],
        default="compress",
        help="with --period: compress (default: the state weight h that makes the slow "
        "s-loop mode fast enough, the fast one capped in the law) or rate_bound (the "
        "design whose fastest s-loop mode is <= beta / T)",
    )
    p.add_argument(
        "--no-compare",
        action="store_true",
        help="skip the side-by-side design on the sector polytopes (same solver; a few "
        "seconds with clarabel, minutes with csdp)",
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
    if args.arm:
        arm_scenario, _ = _load_scenario(args.arm, say=lambda _msg: None)
        if arm_scenario.is_paper_arm:
            raise ValueError(f"--arm {args.arm}: the file has no `arm:` other than the paper's")
        if args.period is not None:
            raise ValueError("--period designs for the paper's arm only; leave out --arm")
        if not args.scenario:
            from fjr_drake.sim.arm import arm_design, design_bounds

            # the rules' design for the arm (the one its runs use), then any override below
            spec = arm_design(arm_scenario)[0].spec
            b = design_bounds(arm_scenario)
            print(
                f"arm of {args.arm}: bounds |dq| <= ({b['dq_max'][0]:g}, {b['dq_max'][1]:g}) "
                f"rad/s from the motion peak ({b['motion_peak_rad_s'][0]:.3g}, "
                f"{b['motion_peak_rad_s'][1]:.3g}) and the pulse kick "
                f"({b['pulse_kick_rad_s'][0]:.3g}, {b['pulse_kick_rad_s'][1]:.3g}) rad/s"
            )
        else:
            spec = dataclasses.replace(spec, params=arm_scenario.nominal)
    if args.period is not None:
        from fjr_drake.design.period import period_design_spec

        spec = period_design_spec(args.period, args.rule, spec)
    changes: dict = {}
    if args.gamma is not None:
        changes.update(gamma=float(args.gamma), rule="max_lambda_min")
    if args.solver:
        changes["solver"] = args.solver
    if changes:
        spec = dataclasses.replace(spec, **changes)
    out = _out_file(args.out)
    design = solve_design(spec, args.backend)  # a DesignError is reported by `main`
    print(design.summary())
    if args.period is not None:
        from fjr_drake.design.period import period_summary

        print(period_summary(design, args.period, args.rule))
    extra = {}
    if not args.no_compare:
        from fjr_drake.design.sdp import compare_polytopes

        extra["polytope_comparison"] = compare_polytopes(spec, backend=args.backend)
        print(polytope_table(extra["polytope_comparison"]))
    out = design.save(out, extra=extra)
    print(f"wrote {out} ({time.perf_counter() - start:.2f} s)")
    return 0


def polytope_table(rows: list[dict]) -> str:
    """The design on each vertex set (`design.sdp.compare_polytopes`) as a text table."""
    lines = [
        "  vertex set           vertices  gamma_min  lambda_min(Q)  gain (q2=0)  gain max"
        "  worst (9) sampled  adversarial"
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"  {r['polytope']:20s} {r['vertices']:8d}  not solved: {r['error'][:60]}")
            continue
        lines.append(
            f"  {r['polytope']:20s} {r['vertices']:8d}  {r['gamma_min']:9.4f}  "
            f"{r['lambda_min_q']:13.4f}  {r['gain_norm']:11.5f}  {r['gain_norm_max']:8.5f}  "
            f"{r['worst_sampled_eig']:17.4f}  {r['adversarial_eig']:11.4f}"
        )
    return "\n".join(lines)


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

    from fjr_drake.analysis.evaluate import evaluate
    from fjr_drake.output.jsonio import jsonable
    from fjr_drake.scenario.scenario import dump_scenario
    from fjr_drake.sim.arm import arm_model
    from fjr_drake.sim.simulate import simulate
    from fjr_drake.studies.paper import write_block_diagram

    scenario, _ = _load_scenario(args.scenario)
    out = _out_dir(args.out)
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

        html = write_animation(path, out / "animation.html", arm=arm_model(scenario))
        print(f"  animation {html}")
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
    p = sub.add_parser(
        "paper",
        help="the paper's experiment on 5 plants: the paper's law, III.C as written, the "
        "baseline and the improved law; tables and figures",
    )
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

    from fjr_drake.sim.arm import arm_model
    from fjr_drake.studies.paper import run_paper

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    start = time.perf_counter()
    base, record = _load_scenario(args.scenario) if args.scenario else (None, {})
    _out_dir(args.out)
    rows = run_paper(args.out, base=base, workers=args.workers, arm_record=record)
    elapsed = time.perf_counter() - start
    print(f"wrote {args.out}/metrics.md, metrics.json, fig1..fig4, runs/ in {elapsed:.0f} s")
    if args.html:
        from fjr_drake.output.animation import write_animation

        out = Path(args.out)
        arm = arm_model(base) if base is not None else None
        html = write_animation(
            out / "runs" / "proposed_nominal.npz", out / "animation.html", arm=arm
        )
        print(f"wrote {html} (the nominal proposed run)")
    for row in rows:
        if "targets_met" in row:
            verdict = "targets met" if row["targets_met"] else "; ".join(row["target_failures"])
            print(f"  {row['label']:28s} {verdict}")
    return 0


def _add_rates(sub) -> None:
    from fjr_drake.studies.rates import RATE_CONTROLLERS, RATES_HZ

    p = sub.add_parser(
        "rates",
        help="control-rate study: sampled-data controllers with realistic sensors, 5 plants",
        description="The controllers as sampled-data controllers with a realistic encoder and "
        "sensor noise, on the nominal and +-20 %% plants, at several control rates (the "
        "improved law designed by its period rule for each). Writes OUT/rates.json, "
        "rates.md, rates.png and runs/; prints the slowest stable rate.",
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
    p.add_argument(
        "--controllers",
        default=",".join(RATE_CONTROLLERS),
        help="comma-separated controllers (default %(default)s)",
    )
    p.set_defaults(func=_cmd_rates)


def _cmd_rates(args) -> int:
    import time

    from fjr_drake.scenario.scenario import CONTROLLERS, PAPER_CASES
    from fjr_drake.studies.rates import RATE_CONTROLLERS, run_rates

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
    controllers = tuple(c for c in args.controllers.split(",") if c)
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if not controllers or unknown or len(set(controllers)) != len(controllers):
        raise ValueError(
            f"--controllers must list distinct controllers among {CONTROLLERS}, "
            f"got {args.controllers!r}"
        )
    start = time.perf_counter()
    base = _load_scenario(args.scenario)[0] if args.scenario else None
    controllers = _arm_controllers(base, controllers, args.controllers, RATE_CONTROLLERS)
    _out_dir(args.out)
    summary = run_rates(
        args.out, base=base, rates=rates, cases=cases, workers=args.workers,
        controllers=controllers,
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    print(f"wrote {args.out}/rates.json, rates.md, rates.png, runs/ in {elapsed:.0f} s")
    for controller, rate in summary["slowest_stable_hz"].items():
        met = summary["slowest_targets_met_hz"][controller]
        print(
            f"  {controller:9s} slowest stable rate: {'none' if rate is None else f'{rate:g} Hz'};"
            f" meeting the targets: {'none' if met is None else f'{met:g} Hz'}"
        )
    return 0


def _add_l2gain(sub) -> None:
    from fjr_drake.studies.l2gain import CONTROLLERS

    p = sub.add_parser(
        "l2gain",
        help="search for the closed loop's worst L2 ratio from w to z, and its linear norm",
        description="Pulses, steps and sinusoids (0.1-300 Hz) on each joint at poses across "
        "the workspace, pulses along two motions, and the linearised loop's worst direction: "
        "the largest ratio found per controller, beside Drake's Linearize of the loop at rest "
        "and its H-infinity norm. Writes OUT/l2gain.json, l2gain.md and two plots.",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--controllers",
        default=",".join(CONTROLLERS),
        help="comma-separated controllers (default %(default)s)",
    )
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--scenario", help="optional base scenario YAML (its constants and design)")
    p.add_argument("--quick", action="store_true", help="a small grid (for a smoke test)")
    p.set_defaults(func=_cmd_l2gain)


def _cmd_l2gain(args) -> int:
    import time

    from fjr_drake.scenario.scenario import CONTROLLERS
    from fjr_drake.studies.l2gain import run_l2gain

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    controllers = tuple(c for c in args.controllers.split(",") if c)
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if not controllers or unknown:
        raise ValueError(f"--controllers must list some of {CONTROLLERS}, got {args.controllers!r}")
    start = time.perf_counter()
    base = _load_scenario(args.scenario)[0] if args.scenario else None
    controllers = _arm_controllers(base, controllers, args.controllers, CONTROLLERS)
    summary = run_l2gain(
        args.out, base=base, controllers=controllers, workers=args.workers, quick=args.quick
    )
    print(
        f"wrote {args.out}/l2gain.json, l2gain.md, two plots in {time.perf_counter() - start:.0f} s"
    )
    for c, r in summary["controllers"].items():
        lw = r["linear_worst"]
        lin = "unstable" if lw is None else f"{lw['hinf_norm']:.4g}"
        print(
            f"  {c:13s} worst ratio found {r['worst_ratio']:.4g} ({r['family']}); linear "
            f"H-inf norm {lin}; gamma = {summary['gamma']:g}"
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
    p.add_argument(
        "--worker-timeout",
        type=float,
        help=f"end with an error when the cluster has had no worker for S seconds "
        f"(default {WORKER_TIMEOUT_S:g})",
        metavar="S",
        **(keep or {"default": WORKER_TIMEOUT_S}),
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar", **keep)


CURVE_SAMPLES = 50
#: `--worker-timeout` (the driver's WORKER_TIMEOUT_S, not imported here to keep `fjr` light).
WORKER_TIMEOUT_S = 120.0


def curve_samples(args) -> int:
    """`--samples` of `fjr sweep curve` (given before or after `curve`), default 50."""
    return CURVE_SAMPLES if args.samples is None else args.samples


def _add_sweep(sub) -> None:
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
    p.add_argument(
        "--retry-failed",
        action="store_true",
        help="also run again the samples stored as failed (a `lost` sample is always run again)",
    )
    p.set_defaults(func=_cmd_sweep)
    verbs = p.add_subparsers(dest="sweep_command", required=False, metavar="{report,curve,replay}")
    # --db may come before the subcommand (`fjr sweep --db X replay ...`): SUPPRESS keeps it.
    db = {"default": argparse.SUPPRESS, "help": "sweep DB (before or after the subcommand)"}

    r = verbs.add_parser("report", help="markdown summary, quantiles, worst samples, plots")
    r.add_argument("--db", **db)
    r.add_argument("--out", required=True, help="output directory")
    r.set_defaults(func=_cmd_sweep_report)

    c = verbs.add_parser(
        "curve",
        help="success rate against the uncertainty level: the paper's law, the baseline and "
        "the improved law",
    )
    _add_sweep_source(c, curve=True)
    c.add_argument("--levels", default="0.1,0.2,0.3,0.4,0.5", help="comma-separated +-levels")
    c.add_argument("--out", required=True, help="directory of the per-level DBs and the plot")
    c.set_defaults(func=_cmd_sweep_curve)

    k = verbs.add_parser("replay", help="re-run one sample; writes the same files as `fjr run`")
    k.add_argument("--db", **db)
    k.add_argument("--sample", type=int, required=True, help="sample id K")
    k.add_argument("--out", required=True, help="output directory")
    k.set_defaults(func=_cmd_sweep_replay)


def _sweep_db(args) -> str:
    if not getattr(args, "db", None):
        raise ValueError(f"--db is required for `fjr sweep {args.sweep_command}`")
    return args.db


def _cmd_sweep_scenario(args):
    from fjr_drake.scenario.scenario import Scenario

    return _load_scenario(args.scenario)[0] if args.scenario else Scenario()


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
    if scenario.design or scenario.by_rule:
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


def _cmd_sweep(args) -> int:
    from fjr_drake.errors import SweepClusterError
    from fjr_drake.scenario.uncertainty import Uncertainty, load_uncertainty
    from fjr_drake.studies.sweep import report as sweep_report
    from fjr_drake.studies.sweep.config import SweepConfig
    from fjr_drake.studies.sweep.driver import run_sweep
    from fjr_drake.studies.sweep.local import forked_local_workers
    from fjr_drake.studies.sweep.store import resume_options

    if args.samples is None or args.db is None:
        raise ValueError("--samples and --db are required (or a subcommand: report, curve, replay)")
    if args.uncertainty:
        uncertainty = load_uncertainty(args.uncertainty)
    else:
        uncertainty = Uncertainty.uniform(0.2 if args.level is None else args.level)
    scenario = _cmd_sweep_scenario(args)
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
        )
    where = args.scheduler or (f"{done.workers} workers" if done.workers else "this process")
    others = f", {done.by_others} by other drivers" if done.by_others else ""
    if done.ran or done.lost or done.by_others:
        print(
            f"{args.db}: {done.ran} samples run ({done.failed} failed runs) in {done.wall_s:.1f} s,"
            f" {done.rate:.3f} samples/s on {where}{others}; {done.skipped} were already done"
        )
    else:
        print(f"{args.db}: all {done.samples} samples were already done")
    _, _, rows = sweep_report.load_sweep(args.db)
    summary = sweep_report.summarize(rows)
    print(f"success: {sweep_report.rate_text(summary)}  [{config.uncertainty.describe()}]")
    if done.lost:
        raise SweepClusterError(
            f"{done.lost} samples were lost: their Dask workers kept dying under them (killed "
            "from outside, out of memory, or crashed by the sample); they are stored as `lost`, "
            "not as results. Re-run the same command to run them"
        )
    return 0


def _cmd_sweep_report(args) -> int:
    from fjr_drake.studies.sweep import report as sweep_report

    db = _sweep_db(args)
    out = _out_dir(args.out)
    summary = sweep_report.write_report(db, out)
    print(f"wrote {args.out}/summary.md, summary.json, metrics_hist.png, metrics_vs_params.png")
    print(f"success: {sweep_report.rate_text(summary)}")
    if summary["lost"]:
        print(f"  {summary['lost']} samples are lost (not counted): re-run the sweep to run them")
    return 0


def _cmd_sweep_curve(args) -> int:
    from fjr_drake.studies.sweep import report as sweep_report
    from fjr_drake.studies.sweep.curve import CURVE_CONTROLLERS, parse_levels, run_curve
    from fjr_drake.studies.sweep.local import forked_local_workers

    levels = parse_levels(args.levels)
    scenario = _cmd_sweep_scenario(args)
    _out_dir(args.out)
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


def _cmd_sweep_replay(args) -> int:
    import json

    from fjr_drake.scenario.scenario import dump_scenario
    from fjr_drake.studies.sweep.replay import replay_differences, replay_scenario

    db = _sweep_db(args)
    scenario, stored, engine = replay_scenario(db, args.sample)
    out = _out_dir(args.out)
    path = out / "scenario.yaml"
    path.write_text(dump_scenario(scenario))
    # Sample K is an ordinary scenario (the base run with its plant factors): run it as `fjr run`.
    _cmd_run(argparse.Namespace(scenario=str(path), out=str(out), html=False))
    if stored is None or stored["status"] == "lost":
        what = "not in" if stored is None else "lost in"
        print(f"sample {args.sample} is {what} {db}: nothing to compare")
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
        _out_file(args.json, "--json").write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fjr", description="Robust backstepping H-infinity control of a flexible-joint arm."
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of an error (before COMMAND)"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_run(sub)
    _add_paper(sub)
    _add_rates(sub)
    _add_l2gain(sub)
    _add_lmi(sub)
    _add_sweep(sub)
    _add_bench(sub)
    return parser


def _command(args) -> str:
    verb = getattr(args, "sweep_command", None)
    return f"{args.command} {verb}" if verb else args.command


def _sigterm_is_interrupt() -> None:
    """SIGTERM (`kill`, a preempted node) stops a command as Ctrl-C does: cleanly."""
    import signal
    import threading

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)


def main(argv: list[str] | None = None) -> int:
    """The `fjr` command; returns its exit status (see the module docstring for the rule)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if argv is None:  # the real command line, not a test calling main([...])
        _sigterm_is_interrupt()
    name = _command(args)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if args.debug:
            raise
        hint = getattr(args, "interrupted", None)
        print(f"fjr {name}: interrupted{f': {hint}' if hint else ''}", file=sys.stderr)
        return 130
    except ERRORS as exc:
        if args.debug:
            raise
        print(f"fjr {name}: error: {_message(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:
        if args.debug:
            raise
        print(
            f"fjr {name}: internal error: {type(exc).__name__}: {one_line(exc)} "
            "(re-run with `fjr --debug ...` for the traceback)",
            file=sys.stderr,
        )
        return 1


def _message(exc: BaseException) -> str:
    """One line for an expected error: an OSError made by Python names its file."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror}"
    import yaml

    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem_mark is not None:
        mark = exc.problem_mark
        return (
            f"{mark.name}:{mark.line + 1}:{mark.column + 1}: YAML syntax error: "
            f"{one_line(exc.problem)}"
        )
    return one_line(exc)


if __name__ == "__main__":
    sys.exit(main())
