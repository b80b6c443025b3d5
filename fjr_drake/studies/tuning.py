"""The tuning of the paper's law for an arm: every constant from its stated rule.

`tune(arm)` applies the rules of `design.tuning` (d, h, gamma, alpha) and two that
need more than algebra:

- Lambda: the smallest multiple of LAMBDA_STEP with which the five cases of the
  paper's experiment (the nominal arm, its masses and stiffnesses x1.2 and x0.8)
  meet every target of `analysis.targets` with the margin TARGET_MARGIN (each
  metric within that fraction of its bound, 0 oscillations where 0 is asked),
  with the other constants by their rules. The steady offset under model error
  falls like 1 / (alpha Lambda), so Lambda is where the perturbed cases' final
  error first fits.
- the baseline's bandwidth: `laws.baseline.best_omega`, the bandwidth with the best
  least damping ratio of the linearised nominal error dynamics.

docs/tuning.md gives the rules and what they give on the paper's arm;
`scripts/tuning.py` reproduces it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.analysis.targets import targets_for, torque_scale
from fjr_drake.design.spec import DesignSpec
from fjr_drake.design.tuning import (
    LAMBDA_STEP,
    PROBE_TAU,
    alpha_rule,
    gamma_rule,
    input_weight_rule,
    state_weight_rule,
)
from fjr_drake.laws.backstepping import BacksteppingConstants, HinfGain
from fjr_drake.laws.baseline import best_omega
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import PlantSpec, Scenario, paper_cases
from fjr_drake.sim.arm import arm_base_spec, resolve_scenario
from fjr_drake.sim.simulate import simulate

__all__ = ["LAMBDA_STEP", "TARGET_MARGIN", "lambda_rule", "margin_failures", "tune"]

#: Every metric must lie within this fraction of its target's bound.
TARGET_MARGIN = 0.75
#: The largest Lambda tried.
LAMBDA_MAX = 200.0


def margin_failures(row: dict, nominal: bool, scale: float = 1.0) -> list[str]:
    """The targets a run misses once each bound is scaled by TARGET_MARGIN (the torque
    limit scaled to the arm by `scale`, `analysis.targets.torque_scale`)."""
    failures = []
    for key, bound in targets_for(nominal, scale).items():
        value = row.get(key, math.nan)
        if not (isinstance(value, int | float) and math.isfinite(value)):
            failures.append(f"{key} is not finite")
        elif value > TARGET_MARGIN * bound:
            failures.append(f"{key} = {value:.4g} > {TARGET_MARGIN:g} x {bound:g}")
    return failures


def lambda_rule(base: Scenario, constants: BacksteppingConstants, gain: HinfGain) -> dict:
    """Lambda by its rule, with the record of each candidate's worst misses."""
    tried = []
    lam = LAMBDA_STEP
    while lam <= LAMBDA_MAX:
        c = replace(constants, lam=[lam, lam])
        runs = paper_cases(replace(base, backstepping=c), ("proposed",))
        misses = []
        scale = torque_scale(base.nominal)
        for sc in runs:
            row = evaluate(simulate(sc, gain=gain))
            nominal = sc.plant == PlantSpec()
            misses += [f"{sc.name}: {f}" for f in margin_failures(row, nominal, scale)]
        tried.append({"lam": lam, "misses": misses[:4]})
        if not misses:
            return {"lam": lam, "tried": tried}
        lam += LAMBDA_STEP
    raise ValueError(f"no Lambda up to {LAMBDA_MAX:g} meets the targets with their margin")


def _weights(h: float, d: float) -> dict:
    spec = DesignSpec.from_weights(h, d)
    return {"H": spec.H, "D": spec.D}


def tune(arm: ArmParams | None = None, base: Scenario | None = None, progress=print) -> dict:
    """Every constant of the paper's law and of the baseline for `arm`, with the record.

    Returns {"d", "h", "gamma", "alpha", "lam", "omega", "record"}; `base` is the
    scenario whose five cases Lambda is judged on (its arm must be `arm`)."""
    from fjr_drake.design.sdp import solve_design

    arm = (ArmParams() if base is None else base.nominal) if arm is None else arm
    if base is None:
        if arm != ArmParams():
            raise ValueError(
                "tune(arm) of an arm other than the paper's needs base: a scenario with that "
                "arm (its trajectory and disturbance set the design's bounds)"
            )
        base = Scenario(engine="fused")
    base = resolve_scenario(base)
    if base.nominal != arm:
        raise ValueError("tune(arm, base): base's arm (base.nominal) must be arm")
    # the design's polytope: the package's default for the paper's arm, else the bounds
    # of the arm's scenario (sim.arm.design_bounds)
    bounds = DesignSpec() if base.is_paper_arm else arm_base_spec(base)
    d = input_weight_rule(arm)
    progress(f"d = {d:.6g} (sqrt(k1 k2), the geometric mean of the stiffnesses)")
    gamma_min = solve_design(
        dataclasses.replace(
            bounds, **_weights(PROBE_TAU * d, d), gamma=None, params=arm, adversarial_starts=0
        )
    ).gamma_min
    h_record = state_weight_rule(arm, d, 2.0 * gamma_min, base=bounds)
    h = h_record["h"]
    progress(
        f"h = {h:.6g} (d x {h / d:g} s: the largest 1-2-5 value of h / d with gain entries "
        "<= 0.1 at 2 gamma_min)"
    )
    g_record = gamma_rule(arm, h, d, base=bounds)
    gamma = g_record["gamma"]
    progress(
        f"gamma = {gamma:g} (gamma_min {g_record['gamma_min']:.4g}; gain within 10 % of its limit)"
    )
    a_record = alpha_rule(arm)
    alpha = a_record["alpha"]
    modes = ", ".join(f"{m:.1f}" for m in a_record["motor_modes_rad_s"])
    progress(f"alpha = {alpha:g} (motor modes {modes} rad/s)")
    design = solve_design(dataclasses.replace(bounds, **_weights(h, d), gamma=gamma, params=arm))
    constants = replace(base.backstepping, alpha1=alpha, alpha2=alpha)
    l_record = lambda_rule(base, constants, HinfGain.from_design(design))
    progress(
        f"Lambda = {l_record['lam']:g} (the smallest multiple of 10 meeting the targets at 75 %)"
    )
    omega = best_omega(arm, q=tuple(base.trajectory.qf))
    progress(f"baseline omega = {omega:.4g} rad/s (best least damping ratio)")
    return {
        "d": d,
        "h": h,
        "gamma": gamma,
        "alpha": alpha,
        "lam": l_record["lam"],
        "omega": omega,
        "record": {"h": h_record, "gamma": g_record, "alpha": a_record, "lam": l_record},
    }
