"""The improved law in closed loop (issue 12), on the logged trajectories: every engine runs
the same loop, a constant load on either side is removed, and the targets of the corners,
of the 1 kHz and the 500 Hz sampled runs and of the nominal paper case hold.

The full measurements (every side, every plant and rate, the sweeps) are the studies'
(`scripts/improved_*.py`, `fjr rates`, `fjr sweep`; docs/improved.md): here one run of
each kind, and all five plants of the sampled runs under `-m slow`.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.analysis.metrics import settle_time
from fjr_drake.analysis.targets import (
    CORNER_TARGETS,
    PEAK_TORQUE_LIMIT,
    STEP_TARGETS,
    missed,
    targets_for,
)
from fjr_drake.codegen.tape import compiler
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import PAPER_CASES, PlantSpec, Scenario
from fjr_drake.scenario.signals import DisturbanceSpec, TrajectorySpec
from fjr_drake.sim.batched import simulate_batch
from fjr_drake.sim.diagram import build_diagram
from fjr_drake.sim.simulate import simulate
from fjr_drake.studies.improved import corner_rows
from fjr_drake.studies.rates import stability
from fjr_drake.systems.controllers import DiscreteController

needs_cc = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")

#: 0.4 s: a short motion, then a step on both sides of a perturbed plant
SHORT = Scenario(
    controller="improved",
    t_end=0.4,
    trajectory=TrajectorySpec(qf=[0.6, 0.3], duration=0.2),
    plant=PlantSpec(mass=1.2, stiffness=0.8, motor_inertia=1.1),
    disturbance=DisturbanceSpec(shape="step", start=0.25, amplitude=50.0, side="both"),
)


@needs_cc
def test_every_engine_runs_the_same_loop():
    """Modular diagram (Python and compiled, periodic and steps-logged), the stepped fused
    engine and the continuous batched engine: the same law, observers and motor side."""
    python = simulate(replace(SHORT, engine="python"))
    compiled = simulate(replace(SHORT, engine="compiled"))
    steps = simulate(replace(SHORT, engine="compiled"), log="steps")
    fused = simulate(replace(SHORT, engine="fused"))
    batched = simulate_batch(SHORT, [SHORT.plant.params()], method="continuous").result(0)
    for run in (python, compiled, steps, fused, batched):
        assert run.ok and run.t.shape == python.t.shape
    np.testing.assert_allclose(python.x, compiled.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(python.tau, compiled.tau, rtol=1e-9, atol=1e-7)
    for run in (steps, fused, batched):  # other integrators: within their tolerance
        assert np.max(np.abs(run.q - compiled.q)) < 1e-5
        assert np.max(np.abs(run.tau - compiled.tau)) < 1e-2 * np.max(np.abs(compiled.tau))
    # the step reaches the motors too: without it the run differs
    on_links = replace(SHORT.disturbance, side="link")
    link_only = simulate(replace(SHORT, engine="fused", disturbance=on_links))
    assert np.max(np.abs(link_only.x[2:4] - fused.x[2:4])) > 1e-3


@pytest.mark.parametrize(
    "side, plant",
    [("link", PlantSpec()), ("motor", PlantSpec()), ("both", PlantSpec()),
     ("link", PlantSpec(mass=1.2, stiffness=0.8, motor_inertia=1.2))],
)  # fmt: skip
def test_the_steady_error_under_a_constant_load_tends_to_zero(side, plant):
    """100 N m on both joints from 2.3 s: the logged error falls window by window to ~0,
    within 1e-3 rad within 0.5 s, with no oscillation and within the torque limit (with
    model error too, which the paper's law leaves as an offset)."""
    sc = Scenario(
        controller="improved",
        engine="fused",
        plant=plant,
        disturbance=DisturbanceSpec(shape="step", side=side),
    )
    run = simulate(sc)
    assert run.ok
    e = np.max(np.abs(run.q - run.q_desired), axis=0)
    windows = [(run.t >= a) & (run.t < a + 0.2) for a in (2.5, 2.9, 3.3, 3.8)]
    peaks = [float(e[w].max()) for w in windows]
    # falling until the integrator's floor (~1e-9 rad at the fused engine's 1e-6 tolerances)
    assert all(b < a or b < 1e-8 for a, b in itertools.pairwise(peaks)), peaks
    assert peaks[-1] < 1e-6 and e[-1] < 1e-7
    row = evaluate(run)
    row["settle_time"] = settle_time(run.t, run.q - run.q_desired, sc.disturbance.start)
    assert not missed(row, STEP_TARGETS), missed(row, STEP_TARGETS)
    if side == "link":  # the paper's law keeps the offset (issue 12: 0.33 rad nominal)
        paper = simulate(replace(sc, controller="proposed"))
        assert np.max(np.abs(paper.q - paper.q_desired)[:, -1]) > 0.1


def test_the_16_corners_of_20_percent_meet_their_targets():
    rows = corner_rows(0.2, ("improved",), workers=1)
    assert len(rows) == 16
    failing = {r["case"]: r["corner_failures"] for r in rows if not r["corner_targets_met"]}
    assert not failing
    assert max(r["peak_torque"] for r in rows) <= PEAK_TORQUE_LIMIT


def _noisy(speed_noise: float, delay: int) -> RealismSpec:
    """The discrete law at 1 kHz with speed sensors of `speed_noise` rad/s (and the
    realistic encoder and angle noise), `delay` samples of delay."""
    realism = RealismSpec.realistic_sensors(1e-3)
    return replace(realism, speed_noise_std=speed_noise, delay_samples=delay)


def _noise_target(rows):
    """Issue 20: final error <= 1e-3 rad and 0 to 1 oscillations after the pulse."""
    for r in rows:
        assert r["ok"], r["error"]
        assert r["final_error"] <= 1e-3 and r["oscillations"] <= 1, (r["case"], r["plant"])


def test_speed_noise_does_not_bias_the_estimate_at_the_heavy_soft_corner():
    """The corner where the released estimate rang most (mass x1.2, stiffness x0.8), at
    1 kHz with 1e-2 rad/s of speed noise and one sample of delay: final error within
    1e-3 rad, at most 1 oscillation. An estimate released towards zero turns such noise
    into a bias towards zero (tests/laws/test_improved.py, the negative control)."""
    rows = corner_rows(
        0.2, ("improved",), workers=1, corners=[(1.2, 0.8, 1.2, 1.2)], realism=_noisy(1e-2, 1)
    )
    _noise_target(rows)


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("speed_noise", [1e-3, 3e-3, 1e-2])
def test_speed_noise_up_to_1e2_does_not_bias_the_estimate_at_the_16_corners(speed_noise, delay):
    _noise_target(corner_rows(0.2, ("improved",), workers=2, realism=_noisy(speed_noise, delay)))


@pytest.mark.slow
def test_the_16_corners_on_a_drive_at_1khz_meet_every_runs_targets():
    rows = corner_rows(0.2, ("improved",), workers=2, realism=RealismSpec.realistic_drive(1e-3))
    assert all(r["targets_met"] for r in rows), [r["target_failures"] for r in rows]
    assert all(r["corner_targets_met"] for r in rows), [r["corner_failures"] for r in rows]


def test_the_nominal_paper_case_recovers_without_oscillation():
    run = simulate(Scenario(controller="improved", engine="fused"))
    row = evaluate(run)
    assert row["targets_met"], row["target_failures"]
    assert row["oscillations"] == 0 and row["recovery_time"] <= 0.3


def _sampled(case: str, rate: float) -> Scenario:
    """The drive of `fjr rates`: the discrete law with encoder-difference speeds, one
    sample of delay and the realistic encoder and angle noise."""
    return Scenario(
        name=case,
        controller="improved",
        plant=PAPER_CASES[case],
        realism=RealismSpec.realistic_drive(1.0 / rate),
    )


def _judge_sampled(run):
    stable, why = stability(run.t, run.q, run.q_desired, run.tau, run.ok, run.error)
    row = evaluate(run)
    return stable, why, row


def _check_1khz(case):
    stable, why, row = _judge_sampled(simulate(_sampled(case, 1000.0)))
    assert stable, why
    targets = {**targets_for(nominal=False), **CORNER_TARGETS}
    assert not missed(row, targets), missed(row, targets)


def _check_500hz(case):
    stable, why, _ = _judge_sampled(simulate(_sampled(case, 500.0)))
    assert stable, why


def test_sampled_at_1khz_on_a_drive_meets_the_targets():
    """The lightest arm (the largest torques) at 1 kHz, the rate's design, speeds from
    the encoder difference and one sample of delay: stable, and the corners' targets
    (final error 1e-3 rad, recovery 0.3 s) beside every run's (the perturbed case's, the
    torque limit, saturation and chattering)."""
    _check_1khz("mass_m20")


def test_sampled_at_500hz_on_a_drive_is_stable():
    _check_500hz("mass_m20")


@pytest.mark.slow
@pytest.mark.parametrize("case", list(PAPER_CASES))
def test_sampled_runs_on_every_paper_plant(case):
    _check_1khz(case)
    _check_500hz(case)


def test_the_diagram_routes_the_disturbance_and_the_applied_torque():
    for side, link, motor in (("link", True, False), ("motor", False, True), ("both", True, True)):
        sc = replace(SHORT, engine="python", disturbance=replace(SHORT.disturbance, side=side))
        parts = build_diagram(sc)
        context = parts.plant.GetMyContextFromRoot(parts.diagram.CreateDefaultContext())
        assert parts.plant.GetInputPort("disturbance").HasValue(context) == link
        assert parts.plant.GetInputPort("motor_disturbance").HasValue(context) == motor
    # continuous: the observer integrates the law's own torque, and with a torque limit
    # the saturated one; sampled: the discrete law integrates the torque it holds itself
    parts = build_diagram(replace(SHORT, engine="python"))
    root = parts.diagram.CreateDefaultContext()
    applied = parts.controller.GetInputPort("applied_tau")
    assert not applied.HasValue(parts.controller.GetMyContextFromRoot(root))
    limited = replace(SHORT, engine="python", realism=RealismSpec(torque_limit=[20.0, 20.0]))
    parts = build_diagram(limited)
    root = parts.diagram.CreateDefaultContext()
    parts.diagram.ExecuteInitializationEvents(root)
    controller = parts.controller.GetMyContextFromRoot(root)
    plant = parts.plant.GetMyContextFromRoot(root)
    np.testing.assert_array_equal(
        parts.controller.GetInputPort("applied_tau").Eval(controller),
        parts.plant.GetInputPort("tau").Eval(plant),
    )
    sampled = build_diagram(replace(SHORT, realism=RealismSpec(control_period=1e-3)))
    assert isinstance(sampled.controller, DiscreteController)
