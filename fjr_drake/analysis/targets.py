"""The targets a run is judged by, and which it misses (pure functions of metric values).

The paper's experiment sets them for the proposed law: the nominal plant must
track exactly and recover without oscillation; the perturbed plants may keep
a small offset. Every run must also keep its torque off its limit and free of
chattering (`CHATTER_TARGETS`). Every controller and study (the sweeps, the rate study) uses
these same numbers; nothing loosens them.
"""

from __future__ import annotations

import math

from fjr_drake.design.tuning import torque_scale

__all__ = [
    "BOUND_RTOL",
    "CHATTER_TARGETS",
    "CORNER_TARGETS",
    "NOMINAL_TARGETS",
    "PEAK_TORQUE_LIMIT",
    "PERTURBED_TARGETS",
    "STEP_TARGETS",
    "SWEEP_TARGETS",
    "exceeds",
    "missed",
    "target_failures",
    "targets_for",
    "torque_scale",
]

#: Nominal plant: no oscillation after the pulse, recovery within 0.3 s, exact tracking.
NOMINAL_TARGETS = {
    "oscillations": 0,
    "recovery_time": 0.3,
    "final_error": 1e-4,
    "max_error_motion": 1e-3,
}
#: Perturbed plants (the controller keeps the nominal model): a few oscillations and a
#: small offset allowed.
PERTURBED_TARGETS = {"oscillations": 2, "recovery_time": 0.6, "final_error": 0.01}
#: N m, every run on the paper's arm: what a motor of this arm's class delivers. On
#: another arm it scales with the arm (`design.tuning.torque_scale`).
PEAK_TORQUE_LIMIT = 300.0
#: Every run: a torque that rides its limit or chatters is not a result, whatever the
#: tracking (`analysis.metrics.saturated_fraction`, `torque_variation_ratio`).
#: - saturated_fraction <= 1 %: the paper's pulse lasts 10 ms, 0.25 % of its 4 s run; a
#:   loop may use its limit while a disturbance acts and shortly after, up to four times
#:   as long, not for good (the paper's law at 1 kHz with a 120 N m limit sits at it for
#:   15 to 20 % of the run, 70 to 98 % of its first 0.5 s, while its tracking targets
#:   hold);
#: - torque_variation_ratio <= 100: two orders of magnitude more torque motion than the
#:   same controller needs on the nominal plant in the ideal loop is chattering, not
#:   control (that law, banging at its limit: 700).
CHATTER_TARGETS = {"saturated_fraction": 0.01, "torque_variation_ratio": 100.0}


#: Issue 12, the improved law under a constant load (100 N m step on both joints, on the
#: link side, the motor side or both): |e| <= 1e-3 rad within 0.5 s of the step
#: (`metrics.settle_time`), no oscillation, and the torque limit.
STEP_TARGETS = {"settle_time": 0.5, "oscillations": 0, "peak_torque": PEAK_TORQUE_LIMIT}
#: Issue 12, the improved law at the 16 corners of +-20 % on mass, stiffness, motor inertia
#: and damping (the paper's pulse), continuous and sampled (issue 20: at 1 kHz on the drive,
#: and with speed noise up to 1e-2 rad/s).
CORNER_TARGETS = {"final_error": 1e-3, "oscillations": 2, "recovery_time": 0.3}
#: Issue 12, the improved law's sweep success rates (1000 samples): level -> at least.
SWEEP_TARGETS = {0.2: 0.995, 0.5: 0.90}


#: A value within this relative distance of its bound meets it: a recovery time is a
#: difference of logged times (2.6 - 2.3 = 0.30000000000000027 s), and a run that recovers
#: on the 300th 1 ms sample meets a 0.3 s target (round-off is ~1e-16 relative, far below
#: any difference a metric resolves).
BOUND_RTOL = 1e-9


def exceeds(value: float, bound: float) -> bool:
    """Whether `value` is above its upper `bound` by more than round-off (`BOUND_RTOL`)."""
    return value > bound + BOUND_RTOL * abs(bound)


def missed(metrics: dict, targets: dict[str, float]) -> list[str]:
    """The `targets` (metric -> upper bound) that `metrics` misses, as readable strings."""
    failures = []
    for key, bound in targets.items():
        value = metrics.get(key, float("nan"))
        if not (isinstance(value, int | float) and math.isfinite(value)):
            failures.append(f"{key} is not finite")
        elif exceeds(value, bound):
            failures.append(f"{key} = {value:.4g} > {bound:g}")
    return failures


def targets_for(nominal: bool, scale: float = 1.0) -> dict[str, float]:
    """The targets of a run on the nominal plant (`nominal`), or on a perturbed one, with
    the torque limit scaled by `scale` (`torque_scale` of the arm; 1 on the paper's).

    Chosen by the plant, never by the run's name: a run named "nominal" on a heavier
    arm is judged as perturbed, and any run on the nominal plant as nominal."""
    targets = dict(NOMINAL_TARGETS if nominal else PERTURBED_TARGETS)
    targets["peak_torque"] = PEAK_TORQUE_LIMIT * scale
    targets.update(CHATTER_TARGETS)
    return targets


def target_failures(metrics: dict, nominal: bool, scale: float = 1.0) -> list[str]:
    """The targets a run misses, as readable strings (empty: all met); `scale` as in
    `targets_for`."""
    return missed(metrics, targets_for(nominal, scale))
