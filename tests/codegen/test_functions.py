"""The compiled plant and laws equal their Python functions."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.codegen.functions import backstepping_function, baseline_function, plant_function
from fjr_drake.laws.backstepping import LAWS, BacksteppingConstants, backstepping_torque
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

NOMINAL = ArmParams()


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x = dyn.static_equilibrium(rng.uniform(-2, 2, 2), NOMINAL) + rng.normal(size=8) * 0.1
        yield x, rng.normal(size=10), rng.normal(size=2)


def test_compiled_plant_equals_python():
    f = plant_function()
    params = NOMINAL.perturbed(mass=1.1, stiffness=0.9)
    for x, _, tau in _random_states(20):
        ext = tau[::-1]
        got = f(np.concatenate([x, tau, ext, params.to_vector()]))
        np.testing.assert_allclose(got, dyn.state_derivative(x, tau, params, ext), rtol=1e-13)


@pytest.mark.parametrize("law", LAWS)
def test_compiled_backstepping_equals_python(gain, law):
    c = (
        BacksteppingConstants.paper_robust_defaults()
        if law == "paper_robust"
        else BacksteppingConstants()
    )
    f = backstepping_function(NOMINAL, gain, c, law)
    for x, ref, _ in _random_states(20, seed=1):
        expected, _ = backstepping_torque(x, ref, NOMINAL, gain, c, law)
        np.testing.assert_allclose(f(np.concatenate([x, ref])), expected, rtol=1e-12, atol=1e-9)


def test_compiled_baseline_equals_python():
    c = BaselineConstants()
    f = baseline_function(NOMINAL, c)
    for x, ref, z in _random_states(20, seed=2):
        tau, err = baseline_torque(x, ref, z, NOMINAL, c)
        got = f(np.concatenate([x, ref, z]))
        np.testing.assert_allclose(got, np.concatenate([tau, err]), rtol=1e-12, atol=1e-9)
