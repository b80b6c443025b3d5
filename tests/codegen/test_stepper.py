"""The compiled stepper (issue 13): the same loop, advanced in C inside a discrete update."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pydrake.systems.primitives import TrajectorySource

from fjr_drake.codegen.functions import loop_function
from fjr_drake.codegen.stepper import stepper_function
from fjr_drake.codegen.tape import compiler
from fjr_drake.design.period import improved_gain, improved_gains
from fjr_drake.laws.improved import improved_law
from fjr_drake.laws.reference import REFERENCE_DERIVATIVES
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import PlantSpec, Scenario
from fjr_drake.scenario.signals import (
    DisturbanceSpec,
    TrajectorySpec,
    make_trajectory,
    reference_at,
)
from fjr_drake.sim.batched import simulate_batch
from fjr_drake.sim.simulate import simulate
from fjr_drake.systems.fused import StepperSettings

pytestmark = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")

NOMINAL = ArmParams()
#: 0.6 s with the pulse inside, its edges off the 50 ms update grid
SHORT = Scenario(
    t_end=0.6,
    trajectory=TrajectorySpec(qf=[0.6, 0.3], duration=0.4, t0=0.05),
    disturbance=DisturbanceSpec(start=0.3013, duration=0.0107, amplitude=40.0),
)


def test_compiled_reference_is_the_trajectory(gain):
    spec = SHORT.trajectory
    stepper = stepper_function("proposed", NOMINAL, SHORT.backstepping, gain)
    traj = np.array([*spec.q0, *spec.qf, spec.t0, spec.duration])
    times = np.array([0.0, 0.03, 0.05, 0.0501, 0.2, 0.37, 0.449999, 0.45, 0.5])
    got = stepper.reference(traj, times)
    for k, t in enumerate(times):
        np.testing.assert_allclose(got[:, k], reference_at(spec, t).ravel(), rtol=1e-12, atol=1e-9)
    # and the TrajectorySource of the modular diagram
    source = TrajectorySource(
        make_trajectory(spec, SHORT.t_end), output_derivative_order=REFERENCE_DERIVATIVES
    )
    context = source.CreateDefaultContext()
    for k, t in enumerate(times):
        context.SetTime(t)
        out = source.get_output_port().Eval(context)
        np.testing.assert_allclose(got[:, k], out, rtol=1e-9, atol=1e-7)


@pytest.mark.parametrize("controller", ["proposed", "baseline", "improved"])
def test_a_step_evaluates_the_traced_loop(gain, controller):
    """The stepper's derivative is `loop_function`'s: a tiny first step moves x by h xdot
    (the link- and motor-side torques of the piece reach the loop's inputs)."""
    sc = replace(SHORT, controller=controller)
    constants = sc.baseline if controller == "baseline" else sc.backstepping
    if controller == "improved":
        constants = improved_gains()
        gain = improved_gain(constants)
    loop = loop_function(controller, NOMINAL, constants, gain if controller != "baseline" else None)
    stepper = stepper_function(
        controller, NOMINAL, constants, gain if controller != "baseline" else None
    )
    w = stepper.width
    rng = np.random.default_rng(1)
    # the controller's own state away from zero; the improved law's estimates far from
    # their references, where the switch between the two rates is flat (near it, it
    # switches within a fraction of a nanosecond)
    x0 = np.concatenate([rng.normal(size=8) * 0.1, rng.normal(size=w - 8) * 10.0])
    if controller == "improved":
        x0[8 + 8 : 8 + 12] = x0[8 + np.array([2, 3, 6, 7])] + 50.0  # d_ref, d_ref_m
        # the smoothed outputs at the observers' own (else they move at ~1e6 N m/s, and
        # a nanosecond's step is no longer a derivative to 1e-5)
        start = improved_law(x0[:8], reference_at(sc.trajectory, 0.0).ravel(), x0[8:],
                             NOMINAL, gain, constants)[2]  # fmt: skip
        x0[8 + 12 : 8 + 14], x0[8 + 14 : 8 + 16] = start.d_f, start.d_f_m
    spec = sc.trajectory
    traj = np.array([*spec.q0, *spec.qf, spec.t0, spec.duration])
    params = np.array([PlantSpec(mass=1.1).params().to_vector()])
    # a constant piece, on the link side in full and on the motor side at half (the
    # multipliers are 1 or 0 in a scenario; 0.5 tells the two sides' inputs apart)
    breaks, ext = np.array([0.0]), np.array([[3.0, -2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5]])
    h = 1e-9
    options = np.array([1.0, 1.0, h, 1e3, 1e-3, h, 1.0])
    state = stepper.initial_state(x0[None, :], h)
    log = np.zeros((1, 10, 1))
    stepper.bind(options, traj, breaks, ext, params, state, log)(0.0, h)
    row = np.concatenate([x0, reference_at(spec, 0.0).ravel(), [3.0, -2.0, 1.5, -1.0], params[0]])
    out = loop(row)
    atol = np.full(w, 1e-4)
    if controller == "improved":
        # the smoothed outputs start at rest but accelerate at ~1e8 1/s^2 (their input,
        # the observers' output, moves at k_f (d - d_f)): h / 2 of that in one step
        atol[8 + 12 : 8 + 16] = 0.2
    step = (state[0, 1 : 1 + w] - x0) / h
    assert np.all(np.abs(step - out[:w]) <= atol + 1e-5 * np.abs(out[:w])), step - out[:w]
    np.testing.assert_allclose(log[0, :8, 0], x0[:8])  # the t = 0 sample, and its torque
    np.testing.assert_allclose(log[0, 8:, 0], out[w:], rtol=1e-12)


@pytest.mark.parametrize("method", ["bs3", "bdf"])
def test_numbers_depend_neither_on_the_period_nor_on_the_batch(gain, method):
    params = [PlantSpec(mass=m).params() for m in (0.85, 1.0, 1.15)]
    settings = StepperSettings(method=method, rtol=1e-7, atol=1e-7)
    base = simulate_batch(SHORT, params, gain, settings=settings)
    assert base.ok and base.t.size == 601
    for period in (0.001, 0.013, 0.05, 1.0):
        other = simulate_batch(SHORT, params, gain, settings=replace(settings, period=period))
        np.testing.assert_array_equal(other.x, base.x)
        np.testing.assert_array_equal(other.tau, base.tau)
    for k, p in enumerate(params):  # alone, and in another batch
        alone = simulate_batch(SHORT, [p], gain, settings=settings)
        np.testing.assert_array_equal(alone.x[0], base.x[k])
        np.testing.assert_array_equal(alone.tau[0], base.tau[k])
    reordered = simulate_batch(SHORT, params[::-1], gain, settings=settings)
    np.testing.assert_array_equal(reordered.x[::-1], base.x)


@pytest.mark.parametrize("method", ["bs3", "bdf"])
def test_a_diverging_arm_fails_alone(gain, diverging, method):
    robust = replace(
        SHORT,
        controller="paper_robust",
        backstepping=diverging,
    )
    settings = StepperSettings(method=method)
    good = simulate_batch(SHORT, [NOMINAL], gain, settings=settings).result(0)
    mixed = simulate_batch(robust, [NOMINAL, NOMINAL], gain, settings=settings)
    assert not mixed.ok and all(f.startswith("diverged at t = ") for f in mixed.failures)
    assert not mixed.result(0).ok and mixed.result(0).error.startswith("diverged at t = ")
    t_fail = float(mixed.failures[0].split("=")[1].split()[0])
    assert 0.0 < t_fail < SHORT.t_end
    # the samples after the failure are NaN, those before are finite
    before = mixed.t < t_fail - 1e-3
    assert np.all(np.isfinite(mixed.x[0][:, before])) and np.isnan(mixed.x[0][:, -1]).all()
    assert good.ok


def test_the_torque_log_is_the_loops_torque_at_the_logged_state(gain):
    run = simulate_batch(SHORT, [NOMINAL], gain).result(0)
    loop = loop_function("proposed", NOMINAL, SHORT.backstepping, gain)
    rows = np.column_stack(
        [
            run.x.T,
            run.reference.T,
            run.disturbance.T,
            np.zeros((run.t.size, 2)),  # the motor side (the scenario's side is the link)
            np.tile(NOMINAL.to_vector(), (run.t.size, 1)),
        ]
    )
    np.testing.assert_allclose(loop.batch(rows)[:, 8:].T, run.tau, rtol=1e-12, atol=1e-9)
    # the disturbance log holds the pulse, on [start, start + duration)
    on = (run.t >= 0.3013) & (run.t < 0.3013 + 0.0107)
    assert np.all(run.disturbance[:, on] == 40.0) and np.all(run.disturbance[:, ~on] == 0.0)


@pytest.mark.parametrize(
    "spec",
    [
        dict(shape="pulse", amplitude=100.0, start=0.3, duration=0.01),
        dict(shape="step", amplitude=-5.0, start=0.2, joints=[1]),
        dict(shape="sine", amplitude=10.0, start=0.1, duration=0.4, frequency=7.0,
             weights=[1.0, -0.5], phases=[0.3, 1.2]),
        dict(shape="none"),
    ],
)  # fmt: skip
def test_disturbance_pieces_are_the_specs_torque(spec):
    """The pieces the compiled loop applies give `DisturbanceSpec.value_at` at every time,
    the sinusoid's inside its piece included."""
    from fjr_drake.codegen.stepper import disturbance_on, disturbance_pieces
    from fjr_drake.scenario.signals import DisturbanceSpec

    d = DisturbanceSpec(**spec)
    breaks, ext = disturbance_pieces(d, 1.0)
    times = np.linspace(0.0, 1.0, 2001)
    want = np.array([d.value_at(t) for t in times]).T
    np.testing.assert_allclose(disturbance_on(breaks, ext, times), want, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def short_reference(gain):
    """SHORT by Drake's RK5 at accuracy 1e-10 in the modular diagram (compiled)."""
    sc = replace(SHORT, engine="compiled")
    sc.simulator.integration_scheme = "runge_kutta5"
    sc.simulator.accuracy = 1e-10
    return simulate(sc, gain=gain)


def _counts(scenario, gain, settings):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from fjr_drake.systems.fused import SteppedArmLoop

    builder = DiagramBuilder()
    loop = builder.AddSystem(SteppedArmLoop(scenario, [NOMINAL], gain, settings))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(scenario.t_end)
    state = loop.integrator_states(loop.GetMyContextFromRoot(simulator.get_context()))[0]
    return {k: int(state[i]) for k, i in loop.stepper.index.items() if k != "h"}


def test_the_stiff_stepper_tracks_rk5_with_fewer_steps(gain, short_reference):
    """bdf (exact Jacobian, Newton) against RK5 1e-10 over a pulse whose edges are off the
    log grid: within 1e-7 rad at rtol = atol = 1e-8 (the error falls with the tolerance),
    in fewer steps and derivative evaluations than bs3 at a 100x looser tolerance (measured:
    658 steps and 1,751 evaluations besides the 601 log samples' torques, against 1,109 and
    3,422), and with few Jacobians."""
    errors = {}
    for tol in (1e-6, 1e-8):
        run = simulate_batch(SHORT, [NOMINAL], gain, settings=StepperSettings("bdf", tol, tol))
        assert run.ok
        errors[tol] = np.max(np.abs(run.result(0).q - short_reference.q))
    assert errors[1e-8] < 1e-7 and errors[1e-8] < errors[1e-6] / 5, errors
    bdf = _counts(SHORT, gain, StepperSettings("bdf", 1e-8, 1e-8))
    bs3 = _counts(SHORT, gain, StepperSettings("bs3", 1e-6, 1e-6))
    samples = 601
    assert bdf["steps"] < 0.75 * bs3["steps"], (bdf, bs3)
    assert bdf["evals"] - samples < 0.6 * (bs3["evals"] - samples), (bdf, bs3)
    assert 0 < bdf["jacs"] < bdf["steps"] / 4 and bdf["order"] >= 2, bdf


def test_the_stiff_stepper_restarts_at_each_edge(gain):
    """A step never crosses a disturbance edge, and the history ends there: the first step
    after the pulse's start starts at it, at order 1."""
    from fjr_drake.codegen.stepper import disturbance_pieces, layout

    stepper = stepper_function("proposed", NOMINAL, SHORT.backstepping, gain, "bdf")
    spec = SHORT.trajectory
    traj = np.array([*spec.q0, *spec.qf, spec.t0, spec.duration])
    breaks, ext = disturbance_pieces(SHORT.disturbance, SHORT.t_end)
    params = np.array([NOMINAL.to_vector()])
    x0 = np.array([[0.0] * 8])
    from fjr_drake.model import dynamics as dyn

    x0[0] = dyn.static_equilibrium(np.asarray(spec.q0, float), NOMINAL)
    options = np.array([1e-8, 1e-8, 0.01, 1e3, 1e-3, 1e-4, SHORT.t_end])
    state = stepper.initial_state(x0, 1e-4)
    log = np.zeros((1, 10, 700))
    advance = stepper.bind(options, traj, breaks, ext, params, state, log)
    lay = layout(stepper.width, "bdf")
    edge = breaks[1]
    advance(0.0, edge)  # the steps up to the edge: the last one ends on it
    assert state[0, 0] == edge and state[0, lay["ORDER"][0]] >= 2
    advance(edge, edge + 1e-9)  # one step more
    assert state[0, lay["DTA"][0]] == edge and state[0, lay["DK"][0]] == 1
    assert state[0, 0] > edge


def test_the_scenarios_fused_section_chooses_the_integrator(gain):
    """`fused:` names the method and tolerances; what it leaves empty is the controller's
    measured choice (`STEPPER_CHOICE`), or the named method's default tolerance."""
    from fjr_drake.scenario.scenario import FusedSpec
    from fjr_drake.systems.fused import STEPPER_CHOICE

    choose = StepperSettings.for_scenario
    assert choose(SHORT).method == STEPPER_CHOICE["proposed"][0] == "bdf"
    assert choose(replace(SHORT, controller="baseline")).method == "dp5"
    chosen = STEPPER_CHOICE["proposed"]
    default = choose(SHORT)
    assert (default.rtol, default.atol, default.h_max) == (chosen[1], chosen[1], chosen[2])
    named = choose(replace(SHORT, fused=FusedSpec(method="bs3")))
    assert (named.method, named.rtol, named.atol, named.h_max) == ("bs3", 1e-6, 1e-6, None)
    assert named.max_step(SHORT) == SHORT.simulator.max_step_size
    tight = choose(replace(SHORT, fused=FusedSpec(rtol=1e-9, max_step=0.02)))
    assert (tight.method, tight.rtol, tight.atol) == ("bdf", 1e-9, chosen[1])
    assert tight.max_step(SHORT) == 0.02
    # ce's choice has its own tolerance and the simulator's longest step
    ce = choose(replace(SHORT, controller="ce"))
    assert (ce.method, ce.rtol, ce.h_max) == STEPPER_CHOICE["ce"]
    assert StepperSettings.from_description(named.describe()) == named
    assert StepperSettings.from_description(tight.describe()) == tight
    with pytest.raises(ValueError, match="unreadable stepper settings 'rk4 fast'"):
        StepperSettings.from_description("rk4 fast")
    # and simulate runs it: bs3's steps are not bdf's
    explicit = simulate(replace(SHORT, engine="fused", fused=FusedSpec(method="bs3")), gain=gain)
    default = simulate(replace(SHORT, engine="fused"), gain=gain)
    by_settings = simulate_batch(SHORT, [NOMINAL], gain, settings=named).result(0)
    np.testing.assert_array_equal(explicit.x, by_settings.x)
    assert not np.array_equal(explicit.x, default.x)
