"""The tuning rules of the paper's law that need no simulation: d, h, gamma and alpha.

Each rule turns the arm into one constant; `studies.tuning` adds Lambda (which
needs the closed loop's runs) and the baseline's bandwidth, and docs/tuning.md
states them with what they give on the paper's arm. The rules:

- d (input weight, D = [0; d I]): the geometric mean of the joint stiffnesses,
  sqrt(k1 k2), the arm's own unit of stiffness, so that K (D^T D)^-1 K is of order one
  like the other blocks of (19). (The paper's stored design rounded it to the power of
  ten nearest, 1000 N m/rad; a rounding made in SI makes the design depend on the
  arm's scale, so the rule no longer rounds.)
- gamma: the smallest value of the 1-2-5 series (1, 2, 5, 10, ...) that is
  feasible and whose gain ||(D^T D)^-1 B2^T P|| (nominal pose) is within
  GAIN_SLACK of its limit for gamma -> infinity: past that, a larger gamma buys no
  gentler gain.
- h (state weight, H = [h I; 0]): h = d tau_h with tau_h (s) the largest value of the
  1-2-5 series whose gain entries at the nominal pose stay within MAX_GAIN_ENTRY rad
  of motor angle per rad/s of s, at gamma = 2 gamma_min (the smallest feasible gamma
  depends on d and the stiffnesses only, not on h); gamma's rule is then applied at
  that h. (z = [h s; d u]: h / d is a time, which no scaling of the arm's masses and
  stiffnesses changes; for d = 1000 the series of tau_h is the series of h.)

Because d scales with the stiffnesses, gamma (the ratio of z to the torque w) and
tau_h are dimensionless or times, and MAX_GAIN_ENTRY is a time too: the same arm with
every mass, inertia, stiffness, motor inertia and damping multiplied by one factor
gets the same gamma and tau_h, hence the same gain (D^T D)^-1 B2^T P and the same
closed loop (tests/sim/test_arm_family.py).
- alpha1 = alpha2: the smallest multiple of ALPHA_STEP at or above the fastest motor
  mode sqrt(k_i / J_i): the (e1, e2) loops then replace the spring-motor dynamics
  instead of being slower than them.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from fjr_drake.design.polytope import controller_gain
from fjr_drake.design.sdp import solve_design, solve_P
from fjr_drake.design.spec import REFERENCE_STATE_TIME, DesignSpec
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

__all__ = [
    "ALPHA_STEP",
    "GAIN_SLACK",
    "LAMBDA_STEP",
    "MAX_GAIN_ENTRY",
    "PROBE_TAU",
    "alpha_rule",
    "gamma_rule",
    "input_weight_rule",
    "lambda_rule",
    "link_modes",
    "one_two_five",
    "state_weight_rule",
    "torque_scale",
]

#: rad of motor angle per rad/s of s: the largest gain entry the H-infinity term may
#: have. The pulse kicks s to a few rad/s, so this keeps u_r within a few tenths of a
#: radian of motor angle, a fraction of the motion.
MAX_GAIN_ENTRY = 0.1
#: The gain may exceed its gamma -> infinity limit by this fraction.
GAIN_SLACK = 0.10
#: rad/s: the motor loops' rates are multiples of this.
ALPHA_STEP = 50.0
#: 1/s: Lambda is a multiple of this (the closed-form rule here and the run-based rule
#: of `studies.tuning`).
LAMBDA_STEP = 10.0
#: s, h / d of the design that finds the smallest gamma before h is chosen, and where
#: the search for h starts: the paper's h = 10 with d = 1000 (spec.REFERENCE_STATE_TIME).
#: gamma_min is set by d and the stiffnesses at dq = 0, and only slightly by h through
#: the speed box.
PROBE_TAU = REFERENCE_STATE_TIME
#: The "infinite" gamma of the gain's limit, as a multiple of the smallest feasible gamma.
_GAMMA_LIMIT_FACTOR = 100.0


#: Poses at which an arm of n joints is searched for its largest gravity torque (seeded
#: uniform over the circle per joint, with q = 0): on the Panda the largest of 4096 is
#: within 1 % of the largest of 65536.
GRAVITY_POSES = 4096


@functools.cache
def _chain_gravity_torque(arm) -> float:
    rng = np.random.default_rng(0)
    q = rng.uniform(-math.pi, math.pi, (GRAVITY_POSES, arm.n))
    q[0] = 0.0
    g = np.asarray(dyn.gravity(q.T, arm), dtype=float)
    return float(np.max(np.abs(g)))


def _largest_gravity_torque(arm: ArmParams) -> float:
    if dyn.is_chain(arm):
        return _chain_gravity_torque(arm)
    q = np.zeros(2)  # stretched out horizontally (q = 0): the largest gravity torques
    return float(np.max(np.abs(np.asarray(dyn.gravity(q, arm), dtype=float))))


def torque_scale(arm: ArmParams) -> float:
    """The factor by which the paper's torques scale on `arm`: its largest gravity torque
    (stretched out horizontally; on an arm of n joints the largest at GRAVITY_POSES poses)
    over the paper arm's, 26.5 N m, the factor by which a
    scenario sized for the arm scales the paper's pulse (scenarios/acrobot_flexible.yaml).
    1 on the paper's arm; the arm with every mass, inertia and stiffness multiplied by f
    has f. The torque limit of the targets (`analysis.targets`) and the improved law's
    switch width (`design.period`) scale by it."""
    return _largest_gravity_torque(arm) / _largest_gravity_torque(ArmParams())


def one_two_five(lo: float, hi: float) -> list[float]:
    """The values 1, 2, 5 x 10^k in [lo, hi], increasing."""
    out = []
    for k in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1):
        for m in (1.0, 2.0, 5.0):
            v = m * 10.0**k
            if lo <= v <= hi:
                out.append(v)
    return out


def input_weight_rule(arm: ArmParams) -> float:
    """d (N m/rad): sqrt(k1 k2), the geometric mean of the joint stiffnesses."""
    return math.sqrt(arm.k1 * arm.k2)


def _spec(arm: ArmParams, h: float, d: float, gamma, base: DesignSpec | None) -> DesignSpec:
    base = DesignSpec() if base is None else base
    H, D = DesignSpec.from_weights(h, d).H, DesignSpec.from_weights(h, d).D
    return dataclasses.replace(base, params=arm, H=H, D=D, gamma=gamma, adversarial_starts=0)


def _gain(spec: DesignSpec) -> np.ndarray:
    """The gain (D^T D)^-1 B2^T P at the nominal pose of the spec's design (its P by
    `solve_P`: the rules compare candidates; the chosen one is solved and verified)."""
    return controller_gain(solve_P(spec), spec.nominal_q2, spec)


def _gain_norm(spec: DesignSpec) -> float:
    return float(np.linalg.norm(_gain(spec), 2))


def gamma_rule(arm: ArmParams, h: float, d: float, base: DesignSpec | None = None) -> dict:
    """gamma by its rule, with the record: the candidates tried and their gains."""
    reference = solve_design(_spec(arm, h, d, None, base))
    gamma_min = reference.gamma_min
    limit = _gain_norm(_spec(arm, h, d, _GAMMA_LIMIT_FACTOR * gamma_min, base))
    tried = []
    for gamma in one_two_five(gamma_min * (1 + 1e-9), _GAMMA_LIMIT_FACTOR * gamma_min):
        gain = _gain_norm(_spec(arm, h, d, gamma, base))
        tried.append({"gamma": gamma, "gain_norm": gain, "above_limit": gain / limit - 1.0})
        if gain <= (1.0 + GAIN_SLACK) * limit:
            return {"gamma": gamma, "gamma_min": gamma_min, "gain_limit": limit, "tried": tried}
    raise ValueError(f"no gamma of the 1-2-5 series up to {_GAMMA_LIMIT_FACTOR:g} gamma_min fits")


def state_weight_rule(
    arm: ArmParams, d: float, gamma: float, base: DesignSpec | None = None, hi: float = 1.0
) -> dict:
    """h = d tau_h by its rule (tau_h in s, 1e-5 up to `hi`), with the record (the largest
    gain entry of each candidate tried, and whether the bound could be met). The gain
    grows with h, so the series is walked from PROBE_TAU: up while the bound holds, or
    down until it does; when no h meets it, the smallest h (the gain's floor)."""
    series = one_two_five(1e-5, hi)
    tried: list[dict] = []

    def entry(k: int) -> float:
        h = d * series[k]
        value = float(np.max(np.abs(_gain(_spec(arm, h, d, gamma, base)))))
        tried.append({"h": h, "max_gain_entry": value})
        return value

    k = min(range(len(series)), key=lambda i: abs(math.log(series[i] / PROBE_TAU)))
    if entry(k) <= MAX_GAIN_ENTRY:
        while k + 1 < len(series) and entry(k + 1) <= MAX_GAIN_ENTRY:
            k += 1
    else:
        while k > 0 and entry(k - 1) > MAX_GAIN_ENTRY:
            k -= 1
        k -= 1
        if k < 0:
            # Even the smallest h exceeds the bound: the gain is held up by the Coriolis
            # terms at the speed box (about 2 m2 l1 lc2 dq_max / k), not by h; a soft or
            # heavy arm gets that floor, recorded.
            return {"h": d * series[0], "tried": tried, "bound_met": False}
    return {"h": d * series[k], "tried": tried, "bound_met": True}


def alpha_rule(arm: ArmParams) -> dict:
    """alpha1 = alpha2 by its rule, with the motor modes it rests on."""
    modes = [math.sqrt(arm.k1 / arm.J1), math.sqrt(arm.k2 / arm.J2)]
    alpha = ALPHA_STEP * math.ceil(max(modes) / ALPHA_STEP)
    return {"alpha": alpha, "motor_modes_rad_s": modes}


def link_modes(arm: ArmParams) -> list[float]:
    """rad/s, sqrt(k_i / M_ii) with the arm stretched (q2 = 0, the largest M_11): the
    link-side natural frequency of each joint with the motor held."""
    M = np.asarray(dyn.mass_matrix(np.zeros(2), arm), float)
    return [math.sqrt(arm.k1 / M[0, 0]), math.sqrt(arm.k2 / M[1, 1])]


def lambda_rule(arm: ArmParams) -> dict:
    """Lambda, closed form (the automatic rule on another arm, `sim.arm`): the smallest
    multiple of LAMBDA_STEP at or above the slowest link mode (`link_modes`). On the
    paper's arm (38.3 and 100 rad/s) it gives 40, the value the run-based rule
    (`studies.tuning.lambda_rule`) gives there."""
    modes = link_modes(arm)
    return {"lam": LAMBDA_STEP * math.ceil(min(modes) / LAMBDA_STEP), "link_modes_rad_s": modes}
