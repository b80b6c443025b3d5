"""The engines agree: modular Python, compiled, fused and batched, against a tight RK5 reference."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import PlantSpec, Scenario
from fjr_drake.sim.batched import simulate_batch
from fjr_drake.sim.simulate import simulate

NOMINAL = ArmParams()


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


def test_a_diverging_batch_is_reported(diverging):
    sc = Scenario(t_end=0.5, controller="paper_robust", backstepping=diverging)
    out = simulate_batch(sc, [NOMINAL])
    assert not out.ok and "diverged" in out.error


def test_fused_engine_refuses_realism():
    sc = Scenario(t_end=0.2)
    sc.realism.torque_limit = [50.0, 50.0]
    with pytest.raises(ValueError, match="realism"):
        simulate_batch(sc, [NOMINAL])


@pytest.mark.parametrize("controller", ["proposed", "baseline"])
def test_step_logging_agrees_with_the_periodic_logs(gain, controller):
    """Issue 13: the modular diagram logged at its steps (no 1 ms stops), resampled."""
    sc = Scenario(controller=controller, t_end=2.5, engine="compiled")
    periodic = simulate(sc, gain=gain)
    steps = simulate(sc, gain=gain, log="steps")
    assert steps.ok and steps.t.shape == periodic.t.shape
    np.testing.assert_allclose(steps.t, periodic.t, atol=1e-12)
    assert np.max(np.abs(steps.q - periodic.q)) < 1e-5
    np.testing.assert_allclose(steps.reference, periodic.reference, atol=1e-9)
    np.testing.assert_array_equal(steps.disturbance, periodic.disturbance)
    assert np.max(np.abs(steps.tau - periodic.tau)) < 0.5  # N m: a high-gain law's torque


def test_step_logging_refuses_what_it_does_not_model():
    sc = Scenario(t_end=0.2)
    sc.realism.torque_limit = [50.0, 50.0]
    with pytest.raises(ValueError, match="steps"):
        simulate(sc, log="steps")
    with pytest.raises(ValueError, match="steps"):
        simulate(Scenario(t_end=0.2, engine="python"), log="steps")


def test_step_logging_tracks_the_tight_reference(tight_reference, gain):
    run = simulate(Scenario(), gain=gain, log="steps")
    ref = tight_reference
    deviation = np.max(np.abs((run.q - run.q_desired) - (ref.q - ref.q_desired)))
    assert run.ok and deviation < 1e-5, deviation


def _at_rest(**disturbance):
    from fjr_drake.scenario.signals import DisturbanceSpec, TrajectorySpec

    return Scenario(
        trajectory=TrajectorySpec(q0=[0.0, 0.0], qf=[0.0, 0.0], duration=1.0),
        disturbance=DisturbanceSpec(start=0.1, joints=[1], **disturbance),
    )


def test_fused_engine_applies_a_sinusoid_as_the_modular_diagram_does(gain):
    """The stepped loop holds the disturbance constant between edges: a sinusoid must
    reach the plant anyway (it runs in the continuous fused loop)."""
    sc = _at_rest(shape="sine", amplitude=10.0, frequency=10.0, duration=0.5)
    sc.t_end, sc.log_period = 0.8, 1.0 / 320.0
    fused = simulate(sc.__class__(**{**sc.__dict__, "engine": "fused"}), gain=gain)
    modular = simulate(sc.__class__(**{**sc.__dict__, "engine": "compiled"}), gain=gain)
    assert fused.ok and modular.ok
    # the sinusoid moves the links by a few mrad: both engines see it
    assert np.max(np.abs(modular.q)) > 1e-3
    # integration error only (accuracy 1e-4, different steps)
    np.testing.assert_allclose(fused.q, modular.q, rtol=0, atol=1e-3 * np.max(np.abs(modular.q)))


def test_fused_engine_ends_between_two_log_samples(gain):
    """t_end off the log grid: the last sample comes from the last block, finite and as
    the modular engine logs it."""
    sc = _at_rest(shape="pulse", amplitude=10.0, duration=0.01)
    sc.t_end = 0.4345
    fused = simulate(sc.__class__(**{**sc.__dict__, "engine": "fused"}), gain=gain)
    modular = simulate(sc.__class__(**{**sc.__dict__, "engine": "compiled"}), gain=gain)
    assert fused.ok, fused.error
    assert fused.t[-1] == pytest.approx(0.434) and np.all(np.isfinite(fused.x))
    np.testing.assert_allclose(fused.q, modular.q, rtol=0, atol=1e-6)


def test_fused_engine_records_the_last_block_when_t_end_rounds_past_an_update(gain):
    """t_end = 1.1 s with a 1/2240 s log (as the L2-gain study's 70 Hz runs): 22 periods
    of 112 samples end 4e-15 s past the last update, and the final forced publish must
    not take the empty block of that update for the full block before it."""
    sc = _at_rest(shape="sine", amplitude=10.0, frequency=70.0, duration=0.5)
    sc.t_end, sc.log_period = 1.1, 1.0 / 2240.0
    fused = simulate(sc.__class__(**{**sc.__dict__, "engine": "fused"}), gain=gain)
    modular = simulate(sc.__class__(**{**sc.__dict__, "engine": "compiled"}), gain=gain)
    assert fused.ok, fused.error
    assert len(fused.t) == 2465 and np.all(np.isfinite(fused.x))
    np.testing.assert_allclose(fused.q, modular.q, rtol=0, atol=1e-6)
