"""`fjr paper`: the paper's experiment on its five plants."""

from __future__ import annotations

from pathlib import Path

from fjr_drake.cli.common import load_scenario, out_dir

__all__ = ["add_parser", "command"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "paper",
        help="the paper's experiment on 5 plants: the paper's law, III.C as written, the "
        "baseline and the improved law; tables and figures",
        description="The paper's experiment (section IV): each controller on the nominal "
        "plant and with the link masses and the joint stiffnesses at +-20 %, the 100 N m "
        "pulse at 2.3 s. Writes OUT/metrics.md and metrics.json (the table, with each "
        "target's verdict), the figures fig1..fig4, tracking_errors.png and torques.png, "
        "the logs runs/*.npz, scenario.json (the base scenario as run: `--scenario` with it "
        "repeats the experiment) and the block diagram. On another arm (--scenario with an "
        "`arm:`, two joints or n) the paper's law, the baseline and the improved law (III.C as "
        "written keeps constants sized on the paper's arm), and OUT/arm.json.",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--scenario", help="base scenario YAML (default: the paper's)")
    p.add_argument(
        "--html",
        action="store_true",
        help="also write the Meshcat animation of the nominal proposed run, OUT/animation.html",
    )
    p.set_defaults(func=command)


def command(args) -> int:
    import time

    from fjr_drake.output import report
    from fjr_drake.sim.arm import arm_model
    from fjr_drake.studies.paper import run_paper

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    start = time.perf_counter()
    base, record = load_scenario(args.scenario) if args.scenario else (None, {})
    out = out_dir(args.out)
    written: list[Path] = []
    rows = run_paper(out, base=base, workers=args.workers, arm_record=record, written=written)
    if args.html:
        from fjr_drake.output.animation import write_animation

        arm = arm_model(base) if base is not None else None
        tip = (base.arm.tip_frame or None) if base is not None else None
        run = out / "runs" / "proposed_nominal.npz"
        written.append(write_animation(run, out / "animation.html", arm=arm, tip_frame=tip))
    elapsed = time.perf_counter() - start
    for row in rows:
        if not row.get("ok", True):
            verdict = f"run failed: {row.get('error', '')}"
        elif "targets_met" in row:
            verdict = (
                "targets met"
                if row["targets_met"]
                else "; ".join(row["target_failures"]) + report.why(row)
            )
        else:
            verdict = (
                f"(the comparison, no targets) recovery {row['recovery_time']:.3g} s, "
                f"{row['oscillations']} oscillations, peak torque {row['peak_torque']:.3g} N m"
            )
        print(f"  {row['label']:28s} {verdict}")
    names = [f"{p.name}/ ({len(rows)} logs)" if p.is_dir() else p.name for p in written]
    print(f"wrote {out}/: {', '.join(names)} in {elapsed:.0f} s")
    return 0
