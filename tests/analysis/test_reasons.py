"""The measured reasons of missed targets: the peak torque's split by (14), the lines that
name its cause, the improved law's e-loop rate behind a slow recovery, and the verdicts
that carry them (`fjr run`, metrics.md)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fjr_drake.analysis import metrics as m
from fjr_drake.analysis.reasons import recovery_reason, torque_reason
from fjr_drake.analysis.targets import target_failures
from fjr_drake.model.params import ArmParams
from fjr_drake.output.report import metrics_markdown, run_summary

ROOT = Path(__file__).resolve().parents[2]
K, B = np.array([1500.0, 1200.0]), np.array([0.05, 0.05])


def _log(n_samples=50, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(8, n_samples))
    tau = rng.normal(size=(2, n_samples))
    tau[1, 17] = -40.0  # the peak: joint 2, sample 17
    return x, tau


def test_the_split_is_the_motor_equation_at_the_peak():
    x, tau = _log()
    split = m.torque_split(x, tau, K, B)
    assert (split["joint"], split["sample"], split["torque"]) == (1, 17, -40.0)
    spring = K[1] * (x[3, 17] - x[1, 17])  # K (theta2 - q2)
    damping = B[1] * x[7, 17]  # B dtheta2
    assert split["spring"] == pytest.approx(spring) and split["damping"] == pytest.approx(damping)
    assert split["motor_inertia"] == pytest.approx(-40.0 - spring - damping)
    # a motor-side disturbance is part of what accelerates the motor
    tau_m = np.full_like(tau, 3.0)
    with_m = m.torque_split(x, tau, K, B, tau_motor=tau_m)
    assert with_m["motor_inertia"] == pytest.approx(split["motor_inertia"] + 3.0)


def test_the_split_of_a_diverged_run_is_nan_and_bad_shapes_are_refused():
    x, tau = _log()
    tau[0, 3] = math.nan
    assert math.isnan(m.torque_split(x, tau, K, B)["motor_inertia"])
    with pytest.raises(ValueError, match="4 n = 8 rows"):
        m.torque_split(x[:6], tau, K, B)


HEAVY_MOTORS = ArmParams(J1=1.0, J2=1.0)  # the paper's arm, motors 10 times heavier


def test_a_peak_in_the_motors_inertia_is_named_as_such():
    split = {"joint": 1, "torque": 490.0, "motor_inertia": 510.0, "spring": -20.0}
    line = torque_reason(split, 300.0, HEAVY_MOTORS, pulse=100.0)
    assert "the peak, 490 N m on joint 2, is 510 N m accelerating motor 2" in line
    assert "J = 1 kg m^2, 34.6 rad/s" in line and "-20 N m in its spring" in line
    assert "scales with the arm's gravity torque (x1), not with its motors' inertia" in line
    assert "pulse" not in line  # the paper's pulse on the paper's links: not a cause
    assert "\n" not in line
    # the motor named is the true plant's (a perturbed plant's motor inertia)
    heavier = ArmParams(J1=1.0, J2=2.0)
    assert "J = 2 kg m^2" in torque_reason(split, 300.0, HEAVY_MOTORS, 100.0, plant=heavier)


def test_a_pulse_larger_than_the_one_sized_for_the_arm_is_named():
    split = {"joint": 0, "torque": 163.5, "motor_inertia": 40.0, "spring": 120.0}
    line = torque_reason(split, 300.0, ArmParams(), pulse=175.0)
    assert "the pulse, 175 N m, is 1.75 times the paper's scaled to this arm" in line
    assert "disturbance.amplitude" in line and "motors' inertia" not in line
    # within 5 % of the scaled pulse: not named
    assert "pulse" not in torque_reason(split, 300.0, ArmParams(), pulse=104.0)


def test_the_recovery_reason_names_what_set_lambda():
    gains = SimpleNamespace(lam=(10.83, 10.83), alpha1=103.9)
    capped = {"alpha_motor_cap": 103.9, "motor_rad_s": [38.7, 34.6],
              "slow_mode_target": 43.3, "slow_mode_reached": 43.3}  # fmt: skip
    line = recovery_reason(gains, capped)
    assert "Lambda = 10.8 1/s, set by the motor loops: alpha = 3 x the slowest motor" in line
    assert "(34.6 rad/s) = 104 1/s" in line
    short = {**capped, "slow_mode_reached": 37.0, "slow_mode_target": 80.0}
    assert "the arm's s-loop reaches 37 1/s of the 80 1/s asked" in recovery_reason(gains, short)
    free = SimpleNamespace(lam=(20.0, 20.0), alpha1=300.0)
    assert recovery_reason(free, {}) == "the improved law's e-loop runs at Lambda = 20 1/s"


def test_the_verdicts_carry_the_reason():
    row = {"case": "nominal", "controller": "improved", "ok": True, "peak_torque": 490.0,
           "targets_met": False, "target_failures": ["peak_torque = 490 > 300"],
           "miss_reason": "the peak, 490 N m on joint 2, is ..."}  # fmt: skip
    verdict = run_summary(row, {"peak_torque": 300.0}).splitlines()[-1]
    assert verdict == (
        "verdict: targets MISSED: peak_torque = 490 > 300 (why: the peak, 490 N m on joint 2, "
        "is ...)"
    )
    assert "MISSED: peak_torque = 490 > 300 (why: the peak, 490 N m" in metrics_markdown([row])
    met = {**row, "peak_torque": 90.0, "targets_met": True, "target_failures": []}
    met.pop("miss_reason")
    assert "why" not in run_summary(met, {"peak_torque": 300.0})


def test_a_run_on_heavy_motors_says_where_its_torque_goes():
    """End to end (the fused engine, to just after the pulse): the improved law on the paper's
    arm with 1 kg m^2 motors misses the torque limit, and the row says it is the motors'."""
    from fjr_drake.analysis.evaluate import evaluate
    from fjr_drake.scenario.scenario import load_scenario
    from fjr_drake.sim.arm import arm_improved, resolve_scenario
    from fjr_drake.sim.simulate import simulate

    base = load_scenario(ROOT / "scenarios" / "arms" / "heavy_motors.yaml")
    base = resolve_scenario(dataclasses.replace(base, t_end=2.5, engine="fused"))
    sc, _ = arm_improved(dataclasses.replace(base, controller="improved"))
    row = evaluate(simulate(sc))
    assert "peak_torque" in " ".join(row["target_failures"])
    assert row["miss_reason"].startswith("peak_torque: the peak, ")
    assert "accelerating motor" in row["miss_reason"]
    assert "not with its motors' inertia" in row["miss_reason"]
    peak = float(row["miss_reason"].split("the peak, ")[1].split(" N m")[0])
    assert peak == pytest.approx(row["peak_torque"], rel=1e-3)


def test_a_recovery_on_the_targets_own_sample_meets_it():
    """2.6 - 2.3 s is 0.30000000000000027 in floats: the run recovered on the 300th 1 ms
    sample, at the 0.3 s target (the Acrobot's improved law was judged to miss by that)."""
    metrics = {"oscillations": 0, "recovery_time": 2.6 - 2.3, "final_error": 0.0,
               "max_error_motion": 0.0, "peak_torque": 1.0, "saturated_fraction": 0.0,
               "torque_variation_ratio": 1.0}  # fmt: skip
    assert metrics["recovery_time"] > 0.3 and target_failures(metrics, nominal=True) == []
    late = target_failures({**metrics, "recovery_time": 0.301}, nominal=True)
    assert late == ["recovery_time = 0.301 > 0.3"]
    row = {"ok": True, **metrics}
    assert run_summary(row, {"recovery_time": 0.3}).endswith("verdict: targets met")
