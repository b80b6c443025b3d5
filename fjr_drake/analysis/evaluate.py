"""One run's row: its metrics, its empirical L2 gain beside gamma, and the targets' verdict.

The chattering measure (`analysis.metrics.torque_variation_ratio`) needs the nominal
run's torque variation: `reference_scenario` says which run that is, and
`reference_variation` simulates it (once per process and reference); a study that runs
the reference anyway hands its value to `evaluate`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from fjr_drake.analysis.certified import certificate_fields
from fjr_drake.analysis.l2gain import empirical_l2_gain, performance_signals
from fjr_drake.analysis.metrics import (
    METRIC_NAMES,
    compute_metrics,
    saturated_fraction,
    torque_split,
    torque_variation,
    torque_variation_ratio,
)
from fjr_drake.analysis.reasons import recovery_reason, torque_reason
from fjr_drake.analysis.targets import PEAK_TORQUE_LIMIT, target_failures, torque_scale
from fjr_drake.design.period import improved_record
from fjr_drake.laws.backstepping import LAWS, HinfGain
from fjr_drake.model import dynamics as dyn
from fjr_drake.scenario.designs import chain_improved_rule, improved_base, improved_rule
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import PlantSpec, Scenario, dump_scenario, scenario_from_yaml
from fjr_drake.sim.diagram import scenario_design
from fjr_drake.sim.results import SimResult
from fjr_drake.sim.simulate import simulate

__all__ = ["evaluate", "is_reference", "miss_reason", "reference_scenario", "reference_variation"]


def reference_scenario(scenario: Scenario) -> Scenario:
    """The nominal run of `scenario`: the same controller, trajectory, disturbance and
    engine on the nominal plant, continuous and ideal (no realism), whose torque moves
    only as much as the task needs. A sampled improved law keeps its design period (its
    gains are those of its rate)."""
    improved = scenario.improved
    if scenario.controller == "improved" and scenario.realism.sampled and improved.period == 0.0:
        period = improved_rule(scenario)[0].design_period  # the arm's rule (`scenario.designs`)
        improved = replace(improved, period=period)
    return replace(
        scenario, name="reference", plant=PlantSpec(), realism=RealismSpec(), improved=improved,
        seed=0,
    )  # fmt: skip


def is_reference(scenario: Scenario) -> bool:
    """Whether `scenario` is its own nominal run (`reference_scenario`)."""
    # the fields `reference_scenario` sets (name and seed aside), compared as values: two
    # YAML dumps per run cost a sweep of the 7-joint arm ~0.1 s a sample
    reference = reference_scenario(scenario)
    return all(
        getattr(scenario, name) == getattr(reference, name)
        for name in ("plant", "realism", "improved")
    )


@functools.cache
def _variation_of(reference_yaml: str) -> float:
    result = simulate(scenario_from_yaml(reference_yaml))
    if not result.ok:
        return math.nan
    return torque_variation(result.t, result.tau)


def reference_variation(scenario: Scenario) -> float:
    """The torque variation (N m/s) of the nominal run of `scenario` (simulated once per
    process; nan if that run fails)."""
    return _variation_of(dump_scenario(reference_scenario(scenario)))


def chatter_fields(result: SimResult, variation: float, reference: float | None) -> dict:
    """`saturated_fraction` and `torque_variation_ratio` of a run (`reference`: the nominal
    run's torque variation; None: found by `reference_variation`)."""
    sc = result.scenario
    if not result.ok:  # a failed run has no measures (and needs no nominal run)
        return dict.fromkeys(
            ("saturated_fraction", "torque_variation_ratio", "reference_torque_variation"),
            math.nan,
        )
    if reference is None:
        reference = variation if is_reference(sc) else reference_variation(sc)
    limit = sc.realism.torque_limit or [math.inf] * result.tau.shape[0]
    return {
        "saturated_fraction": saturated_fraction(result.tau, limit),
        "torque_variation_ratio": torque_variation_ratio(variation, reference),
        "reference_torque_variation": float(reference),
    }


def evaluate(result: SimResult, reference: float | None = None) -> dict:
    """Metrics, empirical L2 gain and target check of one run, as a JSON-able row.

    `reference` is the torque variation of the run's nominal run (`reference_variation`),
    when the caller has it; None: taken from the run itself if it is its own nominal run,
    else simulated."""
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
    metrics.update(chatter_fields(result, metrics["torque_variation"], reference))
    row.update(metrics)
    design = scenario_design(sc)
    # Where the run went against the box the design is certified on (every controller:
    # the states are the plant's; the certificate itself concerns the backstepping laws).
    plant = sc.plant
    row.update(certificate_fields(result.x, plant.mass, plant.stiffness, design.spec))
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
        row["miss_reason"] = miss_reason(result, failures)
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
        row["miss_reason"] = miss_reason(result, failures) if result.ok else ""
    return row


def miss_reason(result: SimResult, failures: list[str]) -> str:
    """The measured reasons of the missed targets that have a known cause, one line
    (`analysis.reasons`; empty when none applies), each after its target's name: the peak
    torque's split at its peak, and the improved law's e-loop rate behind a missed
    recovery."""
    sc = result.scenario
    missed = [f.split(" ")[0] for f in failures]
    reasons = {}
    if "peak_torque" in missed:
        arm = sc.nominal
        side = sc.disturbance.side
        split = torque_split(
            result.x,
            result.tau,
            dyn.stiffness(result.params),
            dyn.damping(result.params),
            tau_motor=result.disturbance if side in ("motor", "both") else None,
        )
        limit = PEAK_TORQUE_LIMIT * torque_scale(arm)
        pulse = float(np.max(np.abs(result.disturbance))) if result.disturbance.size else 0.0
        reasons["peak_torque"] = torque_reason(split, limit, arm, pulse, result.params)
    if "recovery_time" in missed and sc.controller == "improved":
        reasons["recovery_time"] = recovery_reason(*_improved_numbers(sc))
    # in the order of the verdict's misses, each named
    return "; ".join(f"{key}: {reasons[key]}" for key in missed if key in reasons)


def _improved_numbers(sc: Scenario):
    """(gains, record) of the improved law's period rule on the scenario's arm."""
    if dyn.is_chain(sc.nominal):
        gains, _, record = chain_improved_rule(sc)
        return gains, record
    gains, _ = improved_rule(sc)
    return gains, improved_record(sc.improved, sc.realism.control_period, improved_base(sc))
