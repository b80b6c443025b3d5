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
    p.add_argument(
        "--sil",
        metavar="DIR",
        help="software in the loop: run the controller `fjr export` wrote to DIR (the same "
        "scenario's) instead of the package's (a sampled scenario)",
    )
    p.set_defaults(func=command)


def _exported(directory: str, scenario):
    """The exported controller in `directory` (its one NAME.h and NAME.c), loaded for the
    scenario's law."""
    from pathlib import Path

    from fjr_drake.codegen.export import load_exported
    from fjr_drake.sim.diagram import discrete_law

    if not scenario.realism.sampled:
        raise ValueError("--sil needs a sampled scenario: set realism.control_period > 0")
    headers = sorted(Path(directory).glob("*.h"))
    if len(headers) != 1:
        raise ValueError(
            f"--sil {directory}: expected the one NAME.h and NAME.c of `fjr export`, "
            f"found {len(headers)} headers"
        )
    return load_exported(directory, discrete_law(scenario), headers[0].stem)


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
    step = _exported(args.sil, scenario) if args.sil else None
    result = simulate(scenario, step=step)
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
