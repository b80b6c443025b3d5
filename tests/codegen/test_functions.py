"""The compiled plant, laws and loop equal their Python functions."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.codegen.functions import (
    backstepping_function,
    baseline_function,
    improved_function,
    loop_function,
    plant_function,
)
from fjr_drake.design.period import improved_gain, improved_gains
from fjr_drake.laws.backstepping import LAWS, BacksteppingConstants, backstepping_torque
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.laws.improved import IMPROVED_STATE_SIZE, improved_law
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
        ext, ext_m = tau[::-1], 3.0 * tau
        got = f(np.concatenate([x, tau, ext, ext_m, params.to_vector()]))
        want = dyn.state_derivative(x, tau, params, ext, ext_m)
        np.testing.assert_allclose(got, want, rtol=1e-13)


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


@pytest.fixture(scope="module")
def improved():
    gains = improved_gains()
    return improved_gain(gains), gains


def test_compiled_improved_law_equals_python(improved):
    gain, gains = improved
    f = improved_function(NOMINAL, gain, gains)
    rng = np.random.default_rng(3)
    for x, ref, applied in _random_states(10, seed=3):
        z = rng.uniform(-5, 5, IMPROVED_STATE_SIZE)
        for weight in (0.0, 1.0):
            tau, zdot, _ = improved_law(x, ref, z, NOMINAL, gain, gains, applied, weight)
            got = f(np.concatenate([x, ref, z, applied, [weight]]))
            np.testing.assert_allclose(got, np.concatenate([tau, zdot]), rtol=1e-9, atol=1e-9)


def test_compiled_improved_loop_equals_python_on_both_sides(improved):
    gain, gains = improved
    f = loop_function("improved", NOMINAL, gains, gain)
    true = NOMINAL.perturbed(mass=0.9, motor_inertia=1.2)
    rng = np.random.default_rng(4)
    for x, ref, ext in _random_states(10, seed=4):
        z, ext_m = rng.uniform(-5, 5, IMPROVED_STATE_SIZE), rng.normal(size=2) * 10
        tau, zdot, _ = improved_law(x, ref, z, NOMINAL, gain, gains)
        xdot = dyn.state_derivative(x, tau, true, ext, ext_m)
        got = f(np.concatenate([x, z, ref, ext, ext_m, true.to_vector()]))
        np.testing.assert_allclose(got, np.concatenate([xdot, zdot, tau]), rtol=1e-9, atol=1e-9)
