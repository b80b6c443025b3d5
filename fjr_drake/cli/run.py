"""`fjr run`: simulate one scenario and write its logs and metrics."""

from __future__ import annotations

from fjr_drake.cli.common import load_scenario, out_dir

__all__ = ["add_parser", "command"]


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="simulate one scenario (YAML) and write its logs and metrics")
    p.add_argument("--scenario", required=True, help="scenario YAML file (see scenarios/)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--html", action="store_true", help="also write the Meshcat animation, OUT/animation.html"
    )
    p.set_defaults(func=command)


def command(args) -> int:
    import json

    from fjr_drake.analysis.evaluate import evaluate
    from fjr_drake.output.jsonio import jsonable
    from fjr_drake.scenario.scenario import dump_scenario
    from fjr_drake.sim.arm import arm_model
    from fjr_drake.sim.simulate import simulate
    from fjr_drake.studies.paper import write_block_diagram

    scenario, _ = load_scenario(args.scenario)
    out = out_dir(args.out)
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
    if "targets_met" in row:  # the paper's targets, the torque scaled to the arm
        verdict = "met" if row["targets_met"] else "MISSED: " + "; ".join(row["target_failures"])
        print(f"  {'targets':24s} {verdict}")
    return 0 if result.ok else 1
