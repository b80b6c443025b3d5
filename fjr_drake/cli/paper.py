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
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--scenario", help="optional base scenario YAML (default: the paper's)")
    p.add_argument(
        "--html",
        action="store_true",
        help="also write the Meshcat animation of the nominal proposed run, OUT/animation.html",
    )
    p.set_defaults(func=command)


def command(args) -> int:
    import time

    from fjr_drake.sim.arm import arm_model
    from fjr_drake.studies.paper import run_paper

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    start = time.perf_counter()
    base, record = load_scenario(args.scenario) if args.scenario else (None, {})
    out_dir(args.out)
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
