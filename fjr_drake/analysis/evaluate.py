"""One run's row: its metrics, its empirical L2 gain beside gamma, and the targets' verdict."""

from __future__ import annotations

import numpy as np

from fjr_drake.analysis.certified import certificate_fields
from fjr_drake.analysis.l2gain import empirical_l2_gain, performance_signals
from fjr_drake.analysis.metrics import METRIC_NAMES, compute_metrics
from fjr_drake.analysis.targets import target_failures, torque_scale
from fjr_drake.laws.backstepping import LAWS, HinfGain
from fjr_drake.scenario.scenario import PlantSpec
from fjr_drake.sim.diagram import scenario_design
from fjr_drake.sim.results import SimResult

__all__ = ["evaluate"]


def evaluate(result: SimResult) -> dict:
    """Metrics, empirical L2 gain and target check of one run, as a JSON-able row."""
    sc = result.scenario
    row = {
        "controller": sc.controller,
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
    design = scenario_design(sc)
    # Where the run went against the box the design is certified on (every controller:
    # the states are the plant's; the certificate itself concerns the backstepping laws).
    plant = sc.plant
    row.update(
        certificate_fields(result.x[1], result.x[4:6], plant.mass, plant.stiffness, design.spec)
    )
    row["l2_gain"] = float("nan")
    row["gamma"] = float("nan")
    if sc.controller in LAWS and result.ok:
        w, z = performance_signals(
            result.t,
            result.x,
            result.reference,
            result.disturbance,
            result.params,
            sc.nominal,
            HinfGain.from_design(design),
            sc.backstepping.lam,
        )
        row["l2_gain"] = empirical_l2_gain(result.t, w, z)
        row["gamma"] = float(design.gamma)
        failures = target_failures(metrics, sc.plant == PlantSpec(), torque_scale(sc.nominal))
        row["targets_met"] = not failures
        row["target_failures"] = failures
    elif sc.controller in LAWS:
        row["targets_met"] = False
        row["target_failures"] = [f"run failed: {result.error}"]
    elif sc.controller == "improved":
        # the paper's targets, by the plant (no certified gamma: its s-loop is compressed,
        # docs/improved.md; the L2 gain column is left to the certified laws)
        nominal = sc.plant == PlantSpec()
        scale = torque_scale(sc.nominal)
        failures = (
            target_failures(metrics, nominal, scale)
            if result.ok
            else [f"run failed: {result.error}"]
        )
        row["targets_met"] = not failures
        row["target_failures"] = failures
    return row
