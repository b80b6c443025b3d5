"""The paper's experiment (section IV): both controllers on five plants.

`run_paper` simulates every case (in worker processes), saves each run's logs
as `runs/{label}.npz`, computes the metrics and the empirical L2 gain, and
writes `metrics.json`, `metrics.md`, the figures and the block diagram.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fjr_drake.diagram import SimResult, build_diagram, load_gain, simulate
from fjr_drake.l2gain import empirical_l2_gain, performance_signals
from fjr_drake.metrics import METRIC_NAMES, compute_metrics
from fjr_drake.params import ArmParams
from fjr_drake.scenario import Scenario, dump_scenario, paper_cases, scenario_from_yaml

#: Targets of the proposed controller (issue "paper's experiment"); never loosened here.
NOMINAL_TARGETS = {
    "oscillations": 0,
    "recovery_time": 0.3,
    "final_error": 1e-4,
    "max_error_motion": 1e-3,
}
PERTURBED_TARGETS = {"oscillations": 2, "recovery_time": 0.6, "final_error": 0.01}
PEAK_TORQUE_LIMIT = 300.0

VARIANTS = ("combined", "paper_robust")


def targets_for(case: str) -> dict[str, float]:
    targets = dict(NOMINAL_TARGETS if case == "nominal" else PERTURBED_TARGETS)
    targets["peak_torque"] = PEAK_TORQUE_LIMIT
    return targets


def target_failures(metrics: dict, case: str) -> list[str]:
    """The targets a run misses, as readable strings (empty: all met)."""
    failures = []
    for key, bound in targets_for(case).items():
        value = metrics.get(key, float("nan"))
        if not (isinstance(value, int | float) and math.isfinite(value)):
            failures.append(f"{key} is not finite")
        elif value > bound:
            failures.append(f"{key} = {value:.4g} > {bound:g}")
    return failures


def evaluate(result: SimResult) -> dict:
    """Metrics, empirical L2 gain and target check of one run."""
    sc = result.scenario
    row = {
        "controller": sc.controller,
        "variant": sc.backstepping.variant if sc.controller == "proposed" else "",
        "label": sc.label,
        "case": sc.name,
        "ok": result.ok,
        "error": result.error,
        "wall_s": result.wall_s,
    }
    t_dist = sc.disturbance.start
    if result.ok and result.t[-1] >= t_dist:
        metrics = compute_metrics(result.t, result.q, result.q_desired, result.tau, t_dist=t_dist)
    elif result.ok:  # a short run that ends before the disturbance: no window after it
        metrics = compute_metrics(
            result.t, result.q, result.q_desired, result.tau, t_dist=result.t[-1]
        )
        for key in ("peak_error_disturbance", "recovery_time", "oscillations"):
            metrics[key] = float("nan")
        metrics["max_error_motion"] = float(np.max(np.abs(result.q - result.q_desired)))
    else:  # a failed (diverged) run has no meaningful metrics; keep the row, mark it
        metrics = dict.fromkeys(METRIC_NAMES, float("nan"))
    row.update(metrics)
    row["l2_gain"] = float("nan")
    row["gamma"] = float("nan")
    if sc.controller == "proposed" and result.ok:
        from fjr_drake import lmi

        design = lmi.LmiDesign.load(sc.design) if sc.design else lmi.default_design()
        w, z = performance_signals(
            result.t,
            result.x,
            result.reference,
            result.disturbance,
            result.params,
            ArmParams(),
            load_gain(sc),
            sc.backstepping.lam,
            design.H,
            design.D,
        )
        row["l2_gain"] = empirical_l2_gain(result.t, w, z)
        row["gamma"] = float(design.gamma)
        failures = target_failures(metrics, sc.name) if result.ok else ["run failed"]
        row["targets_met"] = not failures
        row["target_failures"] = failures
    elif sc.controller == "proposed":
        row["targets_met"] = False
        row["target_failures"] = [f"run failed: {result.error}"]
    return row


def _run_one(scenario_yaml: str, runs_dir: str) -> dict:
    """Worker: simulate, save the npz log, return the metric row (picklable)."""
    scenario = scenario_from_yaml(scenario_yaml)
    result = simulate(scenario)
    result.save_npz(Path(runs_dir) / f"{scenario.label}.npz")
    return evaluate(result)


def run_cases(scenarios, out: Path, workers: int = 2, progress: bool = True):
    """Simulate `scenarios`, save their npz logs under out/runs, return the metric rows."""
    runs_dir = Path(out) / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    texts = [dump_scenario(sc) for sc in scenarios]
    dirs = [str(runs_dir)] * len(texts)
    rows = []
    bar = tqdm(total=len(scenarios), desc="simulating", unit="run", disable=not progress)
    if workers <= 1:
        results = map(_run_one, texts, dirs)
        pool = None
    else:
        pool = ProcessPoolExecutor(max_workers=workers)
        results = pool.map(_run_one, texts, dirs)
    try:
        for row in results:
            rows.append(row)
            bar.update()
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    return rows


def write_block_diagram(scenario: Scenario, out: Path) -> Path:
    """The Drake block diagram (GetGraphvizString) as .dot, and .png when Graphviz is installed."""
    dot = build_diagram(scenario).diagram.GetGraphvizString(max_depth=1)
    dot_path = out / "block_diagram.dot"
    dot_path.write_text(dot)
    if shutil.which("dot"):
        png = out / "block_diagram.png"
        subprocess.run(["dot", "-Tpng", str(dot_path), "-o", str(png)], check=True)
        return png
    return dot_path


def run_paper(out: str | Path, base: Scenario | None = None, workers: int = 2, progress=True):
    """The whole experiment; returns the metric rows."""
    from fjr_drake import plotting, report

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = Scenario() if base is None else base
    scenarios = paper_cases(base, variants=VARIANTS)
    rows = run_cases(scenarios, out, workers=workers, progress=progress)
    order = {sc.label: i for i, sc in enumerate(scenarios)}
    rows.sort(key=lambda r: order[r["label"]])
    (out / "metrics.json").write_text(json.dumps(jsonable(rows), indent=2))
    (out / "metrics.md").write_text(report.metrics_markdown(rows))
    plotting.paper_figures(out / "runs", out)
    write_block_diagram(replace(base, name="nominal"), out)
    (out / "scenario.json").write_text(json.dumps(jsonable(asdict(base)), indent=2, default=str))
    return rows


def jsonable(obj):
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
