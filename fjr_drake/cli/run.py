"""`fjr run`: simulate one scenario; write its logs, metrics, scenario and figure, and
print its summary with the targets' verdict."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from fjr_drake.cli.common import CONTROLLER_HELP, load_scenario, out_dir

__all__ = ["OUTPUTS", "add_parser", "apply_overrides", "command"]

#: The files of `fjr run` in OUT (besides runs/LABEL.npz); a new run removes those of a
#: previous run in the same OUT, so that no file of the old run stays beside the new ones.
OUTPUTS = (
    "metrics.json",
    "scenario.yaml",
    "run.png",
    "block_diagram.dot",
    "block_diagram.png",
    "animation.html",
)


def add_parser(sub) -> None:
    from fjr_drake.scenario.scenario import CONTROLLERS, ENGINES

    p = sub.add_parser(
        "run",
        help="simulate one scenario (YAML): logs, metrics with the targets' verdict, a figure",
        description="Simulate one scenario and write OUT/runs/LABEL.npz (the logs), "
        "OUT/metrics.json, OUT/scenario.yaml (the scenario as run: `--scenario` with it "
        "repeats the run), OUT/run.png (angles, errors, torques, the disturbance) and the "
        "block diagram; print the metrics with their units and targets, and the verdict. "
        "The files of an earlier `fjr run` in OUT are replaced. Exit status 1 if the run "
        "fails (diverges).",
    )
    p.add_argument("--scenario", required=True, help="scenario YAML file (see scenarios/)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        help=f"override the scenario's `controller:` ({CONTROLLER_HELP}); paper_robust "
        "takes its bounding constants as `fjr paper` does",
    )
    p.add_argument("--t-end", type=float, metavar="T", help="override the scenario's `t_end:` (s)")
    p.add_argument("--engine", choices=ENGINES, help="override the scenario's `engine:`")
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


def apply_overrides(scenario, controller=None, t_end=None, engine=None):
    """The scenario with the command line's overrides (each None: the file's value)."""
    from fjr_drake.laws.backstepping import BacksteppingConstants

    changes: dict = {}
    if controller is not None and controller != scenario.controller:
        changes["controller"] = controller
        if controller == "paper_robust":  # as the paper's experiment runs it (paper_cases)
            changes["backstepping"] = BacksteppingConstants.paper_robust_defaults(
                scenario.backstepping
            )
    if t_end is not None:
        changes["t_end"] = t_end
    if engine is not None:
        changes["engine"] = engine
    if not changes:
        return scenario
    try:
        return replace(scenario, **changes)
    except ValueError as exc:  # the scenario's own check, named by the option
        given = ", ".join(f"--{k.replace('_', '-')} {v!r}" for k, v in changes.items()
                          if k != "backstepping")  # fmt: skip
        raise ValueError(f"{given}: {exc}") from None


def _clear_previous(out: Path, keep: Path) -> list[str]:
    """Remove the files a previous `fjr run` wrote in `out` (its OUTPUTS and the logs of
    the runs its metrics.json names), but not `keep` (the scenario being run, which
    `fjr sweep replay` writes there); returns what was removed."""
    removed = []
    previous = out / "metrics.json"
    labels = []
    if previous.is_file():
        try:
            labels = [row["label"] for row in json.loads(previous.read_text())]
        except (ValueError, KeyError, TypeError):
            labels = []  # not a metrics.json of ours: leave the logs alone
    for name in (*OUTPUTS, *(f"runs/{label}.npz" for label in labels)):
        path = out / name
        if path.is_file() and path.resolve() != keep.resolve():
            path.unlink()
            removed.append(name)
    return removed


def command(args) -> int:
    from fjr_drake.analysis.evaluate import evaluate
    from fjr_drake.analysis.targets import targets_for, torque_scale
    from fjr_drake.output.jsonio import jsonable
    from fjr_drake.output.plotting import run_figure
    from fjr_drake.output.report import run_summary
    from fjr_drake.scenario.scenario import PlantSpec, dump_scenario
    from fjr_drake.sim.arm import arm_model
    from fjr_drake.sim.simulate import simulate
    from fjr_drake.studies.paper import write_block_diagram

    scenario, _ = load_scenario(args.scenario)
    scenario = apply_overrides(
        scenario,
        getattr(args, "controller", None),
        getattr(args, "t_end", None),
        getattr(args, "engine", None),
    )
    out = out_dir(args.out)
    removed = _clear_previous(out, Path(args.scenario))
    step = _exported(args.sil, scenario) if args.sil else None
    result = simulate(scenario, step=step)
    path = result.save_npz(out / "runs" / f"{scenario.label}.npz")
    row = evaluate(result)
    (out / "metrics.json").write_text(json.dumps(jsonable([row]), indent=2))
    (out / "scenario.yaml").write_text(dump_scenario(scenario))
    diagram = write_block_diagram(scenario, out)
    plant = ", ".join(
        f"{k} x{v:g}" for k, v in vars(scenario.plant).items() if v != 1.0
    )  # fmt: skip
    title = (
        f"{scenario.label}: {scenario.controller} on the "
        f"{'nominal plant' if scenario.plant == PlantSpec() else 'plant ' + plant}"
    )
    figure = run_figure(path, out / "run.png", title=title)
    written = [out / "metrics.json", out / "scenario.yaml", figure, path, out / "block_diagram.dot"]
    if diagram.suffix == ".png":
        written.append(diagram)
    status = "ok" if result.ok else f"FAILED ({result.error})"
    print(
        f"{scenario.label}: {status}; {scenario.t_end:g} s simulated in {result.wall_s:.2f} s "
        f"wall (engine {scenario.engine})"
    )
    if scenario.t_end < scenario.disturbance.start + scenario.disturbance.duration:
        print(
            f"  note: the run ends at {scenario.t_end:g} s, before the disturbance "
            f"({scenario.disturbance.start:g} s + {scenario.disturbance.duration:g} s) is over: "
            "the metrics after it are n/a"
        )
    if removed:
        print(f"  (replaced the previous run's files in {out}: {', '.join(removed)})")
    if args.html:
        from fjr_drake.output.animation import write_animation

        arm, tip = arm_model(scenario), scenario.arm.tip_frame or None
        written.append(write_animation(path, out / "animation.html", arm=arm, tip_frame=tip))
    targets = targets_for(scenario.plant == PlantSpec(), torque_scale(scenario.nominal))
    plant_kind = "nominal" if scenario.plant == PlantSpec() else "perturbed"
    print(f"metrics (targets: the paper's experiment, {plant_kind} plant):")
    print(run_summary(row, targets, judged="targets_met" in row))
    print(f"wrote {', '.join(_relative(p, out) for p in written)} in {out}")
    return 0 if result.ok else 1


def _relative(path: Path, out: Path) -> str:
    try:
        return str(Path(path).relative_to(out))
    except ValueError:
        return str(path)
