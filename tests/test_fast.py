"""Issue 6: the compiled and fused fast paths equal the reference path."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake import ArmParams
from fjr_drake import dynamics as dyn
from fjr_drake.codegen import Tape, compile_tape
from fjr_drake.compiled import backstepping_function, baseline_function, plant_function
from fjr_drake.controllers.backstepping import BacksteppingConstants, backstepping_torque
from fjr_drake.controllers.baseline import BaselineConstants, baseline_torque
from fjr_drake.diagram import load_gain, simulate
from fjr_drake.fused import simulate_batch
from fjr_drake.scenario import PlantSpec, Scenario

NOMINAL = ArmParams()


@pytest.fixture(scope="module")
def gain():
    return load_gain(Scenario())


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x = dyn.static_equilibrium(rng.uniform(-2, 2, 2), NOMINAL) + rng.normal(size=8) * 0.1
        yield x, rng.normal(size=10), rng.normal(size=2)


def test_traced_code_is_the_python_function():
    tape = Tape()
    a, b = tape.inputs(2)
    f = compile_tape(tape, [dyn.sin(a) * b**3 / (1.0 + a * a) - dyn.sqrt(b * b + 1.0)], "t_ops")
    for a0, b0 in ((0.3, -1.2), (2.0, 0.5)):
        expected = np.sin(a0) * b0**3 / (1 + a0 * a0) - np.sqrt(b0 * b0 + 1)
        assert f(np.array([a0, b0]))[0] == pytest.approx(expected, rel=1e-15)


def test_compiled_plant_equals_python():
    f = plant_function()
    params = NOMINAL.perturbed(mass=1.1, stiffness=0.9)
    for x, _, tau in _random_states(20):
        ext = tau[::-1]
        got = f(np.concatenate([x, tau, ext, params.to_vector()]))
        np.testing.assert_allclose(got, dyn.state_derivative(x, tau, params, ext), rtol=1e-13)


@pytest.mark.parametrize("variant", ["combined", "ce", "paper_robust"])
def test_compiled_backstepping_equals_python(gain, variant):
    c = (
        BacksteppingConstants.paper_robust_defaults()
        if variant == "paper_robust"
        else BacksteppingConstants(variant=variant)
    )
    f = backstepping_function(NOMINAL, gain, c)
    for x, ref, _ in _random_states(20, seed=1):
        expected, _ = backstepping_torque(x, ref, NOMINAL, gain, c)
        np.testing.assert_allclose(f(np.concatenate([x, ref])), expected, rtol=1e-12, atol=1e-9)


def test_compiled_baseline_equals_python():
    c = BaselineConstants()
    f = baseline_function(NOMINAL, c)
    for x, ref, z in _random_states(20, seed=2):
        tau, err = baseline_torque(x, ref, z, NOMINAL, c)
        got = f(np.concatenate([x, ref, z]))
        np.testing.assert_allclose(got, np.concatenate([tau, err]), rtol=1e-12, atol=1e-9)


@pytest.fixture(scope="module")
def tight_reference(gain):
    """The reference run at tight tolerance: RK5 at accuracy 1e-10."""
    sc = Scenario(engine="compiled")
    sc.simulator.integration_scheme = "runge_kutta5"
    sc.simulator.accuracy = 1e-10
    return simulate(sc, gain=gain)


@pytest.mark.parametrize("engine", ["compiled", "fused"])
def test_fast_paths_track_the_tight_reference(tight_reference, gain, engine):
    """Issue 6: every fast path's tracking error stays within 1e-5 rad of the reference."""
    run = simulate(Scenario(engine=engine), gain=gain)
    ref = tight_reference
    assert run.ok and run.t.shape == ref.t.shape
    deviation = np.max(np.abs((run.q - run.q_desired) - (ref.q - ref.q_desired)))
    assert deviation < 1e-5, deviation


def test_python_and_compiled_engines_agree(gain):
    a = simulate(Scenario(t_end=0.6, engine="python"), gain=gain)
    b = simulate(Scenario(t_end=0.6, engine="compiled"), gain=gain)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.tau, b.tau, rtol=1e-9, atol=1e-8)


@pytest.mark.parametrize("controller", ["proposed", "baseline"])
def test_batch_equals_individual_runs(gain, controller):
    specs = [PlantSpec(mass=0.85), PlantSpec(stiffness=1.15), PlantSpec(mass=1.1, damping=2.0)]
    sc = Scenario(controller=controller, t_end=2.5)
    batch = simulate_batch(sc, [s.params() for s in specs], gain=gain)
    assert batch.ok and batch.x.shape == (3, 8, batch.t.size)
    for k, spec in enumerate(specs):
        single = simulate(Scenario(controller=controller, t_end=2.5, plant=spec), gain=gain)
        # one step sequence for the batch vs one per run: integration error only
        assert np.max(np.abs(batch.result(k).x[0:2] - single.x[0:2])) < 1e-5
        assert batch.result(k).params == spec.params()


def test_a_diverging_batch_is_reported():
    sc = Scenario(t_end=0.5, backstepping=BacksteppingConstants.paper_robust_defaults())
    out = simulate_batch(sc, [NOMINAL])
    assert not out.ok and "diverged" in out.error


def test_fused_engine_refuses_realism():
    sc = Scenario(t_end=0.2)
    sc.realism.torque_limit = [50.0, 50.0]
    with pytest.raises(ValueError, match="realism"):
        simulate_batch(sc, [NOMINAL])
