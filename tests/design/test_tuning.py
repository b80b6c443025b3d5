"""The tuning rules reproduce the constants in use (docs/tuning.md)."""

from __future__ import annotations

import math

import pytest

from fjr_drake.design.spec import DEFAULT_GAMMA, DEFAULT_INPUT_WEIGHT, DEFAULT_STATE_WEIGHT
from fjr_drake.design.tuning import (
    alpha_rule,
    gamma_rule,
    input_weight_rule,
    one_two_five,
    state_weight_rule,
)
from fjr_drake.laws.backstepping import BacksteppingConstants
from fjr_drake.laws.baseline import BaselineConstants, best_omega
from fjr_drake.model.params import ArmParams

ARM = ArmParams()


def test_one_two_five():
    assert one_two_five(0.8, 60) == [1.0, 2.0, 5.0, 10.0, 20.0, 50.0]


def test_d_and_alpha_follow_their_rules():
    # d is the geometric mean of the stiffnesses; the paper's stored design rounded it to
    # its power of ten, DEFAULT_INPUT_WEIGHT
    assert input_weight_rule(ARM) == pytest.approx(1341.64, abs=0.01)
    assert 10.0 ** round(math.log10(input_weight_rule(ARM))) == DEFAULT_INPUT_WEIGHT
    alpha = alpha_rule(ARM)
    assert alpha["alpha"] == BacksteppingConstants().alpha1 == BacksteppingConstants().alpha2
    assert max(alpha["motor_modes_rad_s"]) == pytest.approx(122.47, abs=0.01)
    # the rules follow the arm: stiffer joints, faster motor loops, a d that scales with them
    stiff = ArmParams(k1=15000.0, k2=12000.0)
    assert input_weight_rule(stiff) == pytest.approx(10.0 * input_weight_rule(ARM), rel=1e-12)
    assert alpha_rule(stiff)["alpha"] == 400.0


def test_h_and_gamma_follow_their_rules():
    h = state_weight_rule(ARM, DEFAULT_INPUT_WEIGHT, 2.0 * 0.8333336)
    assert h["h"] == DEFAULT_STATE_WEIGHT
    assert h["tried"][-1]["max_gain_entry"] > 0.1  # the next value breaks the bound
    gamma = gamma_rule(ARM, DEFAULT_STATE_WEIGHT, DEFAULT_INPUT_WEIGHT)
    assert gamma["gamma"] == DEFAULT_GAMMA
    assert gamma["tried"][0]["above_limit"] > 0.1 >= gamma["tried"][-1]["above_limit"]


def test_baseline_bandwidth_follows_its_rule():
    assert best_omega(ARM) == pytest.approx(BaselineConstants().omega, abs=0.05)


@pytest.mark.slow
def test_lambda_follows_its_rule():
    """The full tuning (the Lambda search simulates the five cases per candidate)."""
    from fjr_drake.studies.tuning import tune

    result = tune(progress=lambda *_: None)
    assert result["lam"] == BacksteppingConstants().lam[0]
    assert [t["lam"] for t in result["record"]["lam"]["tried"]] == [10.0, 20.0, 30.0, 40.0]
