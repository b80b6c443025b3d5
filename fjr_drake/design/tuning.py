"""The tuning rules of the paper's law that need no simulation: d, h, gamma and alpha.

Each rule turns the arm into one constant; `studies.tuning` adds Lambda (which
needs the closed loop's runs) and the baseline's bandwidth, and docs/tuning.md
states them with what they give on the paper's arm. The rules:

- d (input weight, D = [0; d I]): the power of ten nearest the geometric mean of
  the joint stiffnesses, so that K (D^T D)^-1 K is of order one like the other
  blocks of (19).
- gamma: the smallest value of the 1-2-5 series (1, 2, 5, 10, ...) that is
  feasible and whose gain ||(D^T D)^-1 B2^T P|| (nominal pose) is within
  GAIN_SLACK of its limit for gamma -> infinity: past that, a larger gamma buys no
  gentler gain.
- h (state weight, H = [h I; 0]): the largest value of the 1-2-5 series whose gain
  entries at the nominal pose stay within MAX_GAIN_ENTRY rad of motor angle per
  rad/s of s, at gamma = 2 gamma_min (the smallest feasible gamma depends on d and
  the stiffnesses only, not on h); gamma's rule is then applied at that h.
- alpha1 = alpha2: the smallest multiple of ALPHA_STEP at or above the fastest motor
  mode sqrt(k_i / J_i): the (e1, e2) loops then replace the spring-motor dynamics
  instead of being slower than them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fjr_drake.design.sdp import solve_design
from fjr_drake.design.spec import DesignSpec
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

__all__ = [
    "ALPHA_STEP",
    "GAIN_SLACK",
    "LAMBDA_STEP",
    "MAX_GAIN_ENTRY",
    "alpha_rule",
    "gamma_rule",
    "input_weight_rule",
    "lambda_rule",
    "link_modes",
    "one_two_five",
    "state_weight_rule",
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
#: The "infinite" gamma of the gain's limit, as a multiple of the smallest feasible gamma.
_GAMMA_LIMIT_FACTOR = 100.0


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
    """d: the power of ten nearest sqrt(k1 k2)."""
    return 10.0 ** round(math.log10(math.sqrt(arm.k1 * arm.k2)))


def _spec(arm: ArmParams, h: float, d: float, gamma, base: DesignSpec | None) -> DesignSpec:
    base = DesignSpec() if base is None else base
    H, D = DesignSpec.from_weights(h, d).H, DesignSpec.from_weights(h, d).D
    return dataclasses.replace(base, params=arm, H=H, D=D, gamma=gamma, adversarial_starts=0)


def gamma_rule(arm: ArmParams, h: float, d: float, base: DesignSpec | None = None) -> dict:
    """gamma by its rule, with the record: the candidates tried and their gains."""
    reference = solve_design(_spec(arm, h, d, None, base))
    gamma_min = reference.gamma_min
    limit = solve_design(_spec(arm, h, d, _GAMMA_LIMIT_FACTOR * gamma_min, base)).gain_norm
    tried = []
    for gamma in one_two_five(gamma_min * (1 + 1e-9), _GAMMA_LIMIT_FACTOR * gamma_min):
        gain = solve_design(_spec(arm, h, d, gamma, base)).gain_norm
        tried.append({"gamma": gamma, "gain_norm": gain, "above_limit": gain / limit - 1.0})
        if gain <= (1.0 + GAIN_SLACK) * limit:
            return {"gamma": gamma, "gamma_min": gamma_min, "gain_limit": limit, "tried": tried}
    raise ValueError(f"no gamma of the 1-2-5 series up to {_GAMMA_LIMIT_FACTOR:g} gamma_min fits")


def state_weight_rule(
    arm: ArmParams, d: float, gamma: float, base: DesignSpec | None = None, hi: float = 1e3
) -> dict:
    """h by its rule, with the record (the largest gain entry of each candidate)."""
    tried, best = [], None
    for h in one_two_five(1e-2, hi):
        design = solve_design(_spec(arm, h, d, gamma, base))
        entry = float(np.max(np.abs(design.gain)))
        tried.append({"h": h, "max_gain_entry": entry})
        if entry > MAX_GAIN_ENTRY:
            break
        best = h
    if best is None:
        raise ValueError(f"even h = 0.01 gives gain entries above {MAX_GAIN_ENTRY} rad per rad/s")
    return {"h": best, "tried": tried}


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
