"""The paper's experiment (section IV): the controllers on five plants, with figures.

`run_paper` simulates every case (in worker processes), saves each run's logs
as `runs/{label}.npz`, computes the metrics and the empirical L2 gain
(`analysis.evaluate`), and writes `metrics.json`, `metrics.md`, the figures and
the block diagram. `run_cases` is the pool the other studies share: it runs the
nominal runs the chattering measure compares with first (those in the list, and the
others alone), so that each is simulated once.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

from fjr_drake.analysis.evaluate import evaluate, is_reference, reference_scenario
from fjr_drake.analysis.targets import PEAK_TORQUE_LIMIT, torque_scale
from fjr_drake.output import plotting, report
from fjr_drake.output.jsonio import jsonable
from fjr_drake.scenario.scenario import (
    PAPER_CONTROLLERS,
    Scenario,
    dump_scenario,
    paper_cases,
    scenario_from_yaml,
    scenario_json,
)
from fjr_drake.sim.arm import arm_improved, resolve_scenario
from fjr_drake.sim.diagram import build_diagram
from fjr_drake.sim.simulate import simulate
from fjr_drake.studies.pool import map_in_pool, worker_pool

__all__ = ["ARM_CONTROLLERS", "ARM_LEFT_OUT", "run_cases", "run_paper", "write_block_diagram"]


def _run_one(scenario_yaml: str, runs_dir: str, reference: float | None = None) -> dict:
    """Worker: simulate, save the npz log (unless `runs_dir` is empty), return the metric
    row (picklable); `reference` is the nominal run's torque variation."""
    scenario = scenario_from_yaml(scenario_yaml)
    result = simulate(scenario)
    if runs_dir:
        result.save_npz(Path(runs_dir) / f"{scenario.label}.npz")
    return evaluate(result, reference)


def run_cases(scenarios, out: Path, workers: int = 2, progress: bool = True):
    """Simulate `scenarios`, save their npz logs under out/runs, return the metric rows.

    The nominal runs of the chattering measure (`analysis.evaluate.reference_scenario`)
    go first: the scenarios that are their own, then the others alone (not saved); every
    other scenario then gets its reference's torque variation."""
    runs_dir = Path(out) / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    texts = [dump_scenario(sc) for sc in scenarios]
    keys = [dump_scenario(reference_scenario(sc)) for sc in scenarios]
    own = [i for i, sc in enumerate(scenarios) if is_reference(sc)]
    owned = {keys[i] for i in own}
    alone = list(dict.fromkeys(k for k in keys if k not in owned))
    first = [texts[i] for i in own] + alone
    dirs = [str(runs_dir)] * len(own) + [""] * len(alone)
    rest = [i for i in range(len(scenarios)) if i not in set(own)]
    with worker_pool(workers) as pool:
        done = map_in_pool(
            _run_one, first, dirs, [None] * len(first), progress=progress,
            desc="nominal runs", workers=workers, pool=pool,
        )  # fmt: skip
        variation = {keys[i]: row["torque_variation"] for i, row in zip(own, done, strict=False)}
        for key, row in zip(alone, done[len(own) :], strict=True):
            variation[key] = row["torque_variation"]
        others = map_in_pool(
            _run_one, [texts[i] for i in rest], [str(runs_dir)] * len(rest),
            [variation[keys[i]] for i in rest], progress=progress, desc="simulating",
            workers=workers, pool=pool,
        )  # fmt: skip
    rows: list = [None] * len(scenarios)
    for i, row in zip(own, done, strict=False):
        rows[i] = row
    for i, row in zip(rest, others, strict=True):
        rows[i] = row
    return rows


def write_block_diagram(scenario: Scenario, out: Path) -> Path:
    """The Drake block diagram (GetGraphvizString) as .dot, and .png when Graphviz is
    installed; the scenario's arm is resolved first (its designs are cached)."""
    dot = build_diagram(resolve_scenario(scenario)).diagram.GetGraphvizString(max_depth=1)
    dot_path = out / "block_diagram.dot"
    dot_path.write_text(dot)
    if shutil.which("dot"):
        png = out / "block_diagram.png"
        subprocess.run(["dot", "-Tpng", str(dot_path), "-o", str(png)], check=True)
        return png
    return dot_path


def _with_dot(path: Path) -> list[Path]:
    """The block diagram's files: the .dot, and the .png `write_block_diagram` returns
    when Graphviz made one."""
    dot = path.with_suffix(".dot")
    return [dot] if path == dot else [dot, path]


#: The controllers of the experiment on an arm that is not the paper's: the paper's law
#: and the baseline with constants by the tuning rules, and the improved law by its period
#: rule on the arm (design.period). III.C as written takes its bounding constants from runs
#: on the paper's arm (docs/paper_robust.md): left out.
ARM_CONTROLLERS = ("proposed", "baseline", "improved")
#: Why the controllers of PAPER_CONTROLLERS that are not in ARM_CONTROLLERS are left out
#: on another arm (said in its metrics.md).
ARM_LEFT_OUT = {
    "paper_robust": "on an arm other than the paper's it is left out, because its bounding "
    "constants were measured along runs on the paper's arm (docs/paper_robust.md)",
}


def run_paper(
    out: str | Path,
    base: Scenario | None = None,
    workers: int = 2,
    progress=True,
    arm_record: dict | None = None,
    written: list | None = None,
):
    """The whole experiment; returns the metric rows. With an arm other than the paper's
    (`base.arm`) the controllers are ARM_CONTROLLERS, and `out/arm.json` records the arm,
    its tuned constants and its design (`arm_record`, from `sim.arm.resolve_scenario`).

    `out/scenario.json` is the base scenario as run (arm resolved): `fjr paper
    --scenario` with it repeats the experiment, `fjr run --scenario` its nominal run of
    the paper's law. `written`, a list, receives the path of every file and of the
    runs/ directory, in the order written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = [] if written is None else written
    base = Scenario() if base is None else base
    record = dict(arm_record or {})
    base = resolve_scenario(base, record=record)
    controllers = PAPER_CONTROLLERS if base.is_paper_arm else ARM_CONTROLLERS
    if not base.is_paper_arm:
        # the improved law designed here once (and cached): the workers read its file;
        # where its rule refuses the arm, the others run and the reason is recorded
        try:
            designed, record["improved"] = arm_improved(replace(base, controller="improved"))
            base = replace(base, improved=designed.improved)
        except ValueError as exc:
            record["improved"] = {"refused": str(exc)}
            controllers = tuple(c for c in controllers if c != "improved")
            if progress:
                print(f"  (improved left out: {exc})")
        (out / "arm.json").write_text(json.dumps(jsonable(record), indent=2))
        files.append(out / "arm.json")
    elif (out / "arm.json").is_file():  # an earlier run on another arm in the same `out`
        (out / "arm.json").unlink()
    scenarios = paper_cases(base, controllers=controllers)
    rows = run_cases(scenarios, out, workers=workers, progress=progress)
    files.append(out / "runs")
    order = {sc.label: i for i, sc in enumerate(scenarios)}
    rows.sort(key=lambda r: order[r["label"]])
    (out / "metrics.json").write_text(json.dumps(jsonable(rows), indent=2))
    refused = record.get("improved", {}).get("refused", "")
    reasons = {**ARM_LEFT_OUT, "improved": f"its period rule refused this arm: {refused}"}
    left_out = {c: reasons[c] for c in PAPER_CONTROLLERS if c not in controllers}
    limit = PEAK_TORQUE_LIMIT * torque_scale(base.nominal)
    (out / "metrics.md").write_text(report.metrics_markdown(rows, left_out, limit))
    files += [out / "metrics.json", out / "metrics.md"]
    files += plotting.paper_figures(out / "runs", out)
    files += _with_dot(write_block_diagram(replace(base, name="nominal"), out))
    (out / "scenario.json").write_text(scenario_json(replace(base, name="nominal")))
    files.append(out / "scenario.json")
    return rows
