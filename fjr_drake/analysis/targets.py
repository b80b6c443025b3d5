"""The targets a run is judged by, and which it misses (pure functions of metric values).

The paper's experiment sets them for the proposed law: the nominal plant must
track exactly and recover without oscillation; the perturbed plants may keep
a small offset. Every controller and study (the sweeps, the rate study) uses
these same numbers; nothing loosens them.
"""

from __future__ import annotations

import math

__all__ = [
    "NOMINAL_TARGETS",
    "PEAK_TORQUE_LIMIT",
    "PERTURBED_TARGETS",
    "target_failures",
    "targets_for",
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
#: N m, every run: what a motor of this arm's class delivers.
PEAK_TORQUE_LIMIT = 300.0


def targets_for(nominal: bool) -> dict[str, float]:
    """The targets of a run on the nominal plant (`nominal`), or on a perturbed one.

    Chosen by the plant, never by the run's name: a run named "nominal" on a heavier
    arm is judged as perturbed, and any run on the nominal plant as nominal."""
    targets = dict(NOMINAL_TARGETS if nominal else PERTURBED_TARGETS)
    targets["peak_torque"] = PEAK_TORQUE_LIMIT
    return targets


def target_failures(metrics: dict, nominal: bool) -> list[str]:
    """The targets a run misses, as readable strings (empty: all met)."""
    failures = []
    for key, bound in targets_for(nominal).items():
        value = metrics.get(key, float("nan"))
        if not (isinstance(value, int | float) and math.isfinite(value)):
            failures.append(f"{key} is not finite")
        elif value > bound:
            failures.append(f"{key} = {value:.4g} > {bound:g}")
    return failures
