"""Why a run missed a target, measured: one line per missed target that has a known cause.

A verdict that only says "peak_torque = 490 > 300" leaves the user to find out whether the
law, the arm or the scenario is at fault. These functions read the cause off the run's log
and off the constants the rules chose (pure functions of numbers, no simulation):

- a peak torque above the limit: the motor equation (14) at the peak, split into the torque
  that accelerates the motor (J ddtheta), the spring's and the damping's
  (`analysis.metrics.torque_split`). The limit scales with the arm's largest gravity
  torque (`design.tuning.torque_scale`), and the paper's pulse is sized by the same
  factor, so a peak that goes into the motors' own inertia, or a pulse larger than the
  one scaled to the arm, is what the scaling leaves out;
- the improved law's recovery above its target: the e-loop's rate Lambda the period rule
  gave it, and what lowered it (the arm's s-loop, or alpha capped at 3 times the slowest
  motor frequency, `design.period.MOTOR_ALPHA_RATIO`).
"""

from __future__ import annotations

import math

from fjr_drake.design.period import MOTOR_ALPHA_RATIO
from fjr_drake.design.tuning import torque_scale
from fjr_drake.model import dynamics as dyn
from fjr_drake.scenario.signals import DisturbanceSpec

__all__ = ["PAPER_PULSE", "recovery_reason", "torque_reason"]

#: N m: the paper's pulse, the one a scenario sized for its arm scales by torque_scale.
PAPER_PULSE = DisturbanceSpec().amplitude
#: A pulse more than this much above the one scaled to the arm is named as a cause
#: (5 %: the scaled pulses of the shipped scenarios are rounded to 3 or 4 digits).
PULSE_EXCESS = 1.05


def torque_reason(split: dict, limit: float, arm, pulse: float, plant=None) -> str:
    """The measured reason of a peak torque above `limit` (N m), one line: `split` is
    `analysis.metrics.torque_split` of the run, `arm` its nominal arm (the one the limit
    is scaled to), `pulse` the largest |disturbance| of the run (N m), `plant` the true
    plant whose motor is named (default: `arm`)."""
    torque = split["torque"]
    if not math.isfinite(torque):
        return "the run's torque is not finite"
    j = split["joint"]
    motor = arm if plant is None else plant
    J = float(dyn.motor_inertia(motor)[j])
    K = float(dyn.stiffness(motor)[j])
    scale = torque_scale(arm)
    head = (
        f"the peak, {abs(torque):.4g} N m on joint {j + 1}, is {split['motor_inertia']:.4g} N m "
        f"accelerating motor {j + 1} (J = {J:.3g} kg m^2, {math.sqrt(K / J):.3g} rad/s) and "
        f"{split['spring']:.4g} N m in its spring"
    )
    sized = PAPER_PULSE * scale
    causes = []
    if abs(split["motor_inertia"]) >= 0.5 * abs(torque):
        causes.append(
            f"the limit, {limit:.4g} N m, scales with the arm's gravity torque (x{scale:.3g}), "
            "not with its motors' inertia"
        )
    if pulse > PULSE_EXCESS * sized:
        causes.append(
            f"the pulse, {pulse:.4g} N m, is {pulse / sized:.3g} times the paper's scaled to "
            f"this arm ({PAPER_PULSE:g} x {scale:.3g} = {sized:.4g} N m: disturbance.amplitude)"
        )
    return "; ".join([head, *causes])


def recovery_reason(gains, record: dict) -> str:
    """The measured reason of the improved law's recovery above its target, one line:
    `gains` its `ImprovedGains`, `record` the period rule's record on the arm
    (`design.period.improved_record`)."""
    lam = gains.lam[0]
    text = f"the improved law's e-loop runs at Lambda = {lam:.3g} 1/s"
    reached, target = record.get("slow_mode_reached"), record.get("slow_mode_target")
    cap = record.get("alpha_motor_cap")
    if reached is not None and target is not None and reached < target:
        return (
            f"{text}, lowered by the rule: the arm's s-loop reaches {reached:.3g} 1/s of the "
            f"{target:.3g} 1/s asked"
        )
    if cap is not None and math.isclose(gains.alpha1, cap, rel_tol=1e-9):
        slowest = float(min(record.get("motor_rad_s") or [cap / MOTOR_ALPHA_RATIO]))
        return (
            f"{text}, set by the motor loops: alpha = {MOTOR_ALPHA_RATIO:g} x the slowest motor "
            f"frequency ({slowest:.3g} rad/s) = {cap:.3g} 1/s"
        )
    return text
