"""The CasADi/CVODES peer of `fjr bench` (issue 13) is the package's own closed loop, traced."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from fjr_drake.analysis.evaluate import evaluate  # noqa: E402
from fjr_drake.codegen.tape import compiler  # noqa: E402
from fjr_drake.errors import CompilerNotFound  # noqa: E402
from fjr_drake.laws.backstepping import backstepping_torque  # noqa: E402
from fjr_drake.laws.baseline import baseline_torque  # noqa: E402
from fjr_drake.model import dynamics as dyn  # noqa: E402
from fjr_drake.model.params import ArmParams  # noqa: E402
from fjr_drake.scenario.scenario import Scenario  # noqa: E402
from fjr_drake.scenario.signals import DisturbanceSpec, reference_at  # noqa: E402
from fjr_drake.scenario.uncertainty import Uncertainty  # noqa: E402
from fjr_drake.sim.simulate import simulate  # noqa: E402
from fjr_drake.studies import casadi_peer as cp  # noqa: E402
from fjr_drake.studies.sweep.config import SweepConfig, draw_factors  # noqa: E402

NOMINAL = ArmParams()
needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")


def _samples(n, nx, seed=0):
    """Random (t, x, p, plant, [tau_ext, tau_m]) across t < 0, the motion and the hold."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        t = [-0.5, 0.3, 1.0, 1.7, 2.0, 3.2][i % 6] + rng.uniform(0, 0.05)
        plant = NOMINAL.perturbed(mass=rng.uniform(0.8, 1.2), stiffness=rng.uniform(0.8, 1.2))
        x = dyn.static_equilibrium(rng.uniform(-2, 2, 2), plant) + rng.normal(size=8) * 0.1
        if nx == 10:
            x = np.concatenate([x, rng.normal(size=2) * 0.01])
        ext = rng.normal(size=4) * 50.0  # the link and the motor side
        yield t, x, np.concatenate([plant.to_vector(), ext]), plant, ext


def _expected(scenario, t, x, plant, ext, gain):
    ref = reference_at(scenario.trajectory, t).ravel()
    if scenario.controller == "baseline":
        tau, zdot = baseline_torque(x[:8], ref, x[8:], NOMINAL, scenario.baseline)
    else:
        tau, _ = backstepping_torque(
            x, ref, NOMINAL, gain, scenario.backstepping, scenario.controller
        )
        zdot = np.zeros(0)
    xdot = dyn.state_derivative(x[:8], tau, plant, ext[:2], ext[2:])
    return np.concatenate([xdot, zdot]), tau, ref


def test_sx_arrays_go_through_the_pure_functions():
    x = cp.sx_array(ca.SX.sym("x", 8))
    assert hasattr(x[0], "cos") and hasattr(x[0], "sqrt")
    xdot = dyn.state_derivative(x, x[2:4], NOMINAL)
    assert xdot.shape == (8,) and all(isinstance(v, ca.SX) for v in xdot)


def test_reference_is_the_closed_form():
    spec = Scenario().trajectory
    t = ca.SX.sym("t")
    f = ca.Function("ref", [t], [ca.vertcat(*cp.reference_sx(spec, t))])
    for ti in (-1.0, 0.0, 1e-3, 0.7, 1.0, 1.999, 2.0, 2.5, 4.0):
        np.testing.assert_allclose(
            f(ti).full().ravel(), reference_at(spec, ti).ravel(), rtol=1e-12, atol=1e-12
        )


@pytest.mark.parametrize("controller", ["proposed", "ce", "baseline"])
def test_traced_rhs_equals_the_package_functions(gain, controller):
    scenario = Scenario(controller=controller)
    graph = cp.loop_graph(scenario, gain)
    f = graph.rhs_function()
    for t, x, p, plant, ext in _samples(24, graph.nx, seed=3):
        ode, tau, ref = (v.full().ravel() for v in f(t, x, p))
        e_ode, e_tau, e_ref = _expected(scenario, t, x, plant, ext, gain)
        assert np.max(np.abs(ode - e_ode) / np.maximum(np.abs(e_ode), 1.0)) < 1e-12
        np.testing.assert_allclose(tau, e_tau, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(ref, e_ref, rtol=1e-12, atol=1e-12)


@needs_cc
def test_compiled_loop_has_the_exact_jacobian(gain):
    loop = cp.CasadiLoop(_short("proposed"), "compiled", gain=gain)
    jac = loop.dae.jacobian()
    assert jac.name() == f"jac_{loop.dae.name()}"
    graph = loop.graph
    exact = ca.Function("J", [graph.t, graph.x, graph.p], [ca.jacobian(graph.ode, graph.x)])
    for t, x, p, *_ in _samples(6, 8, seed=5):
        outs = jac(t=t, x=x, z=[], p=p, u=[], out_ode=0, out_alg=[], out_quad=[], out_zero=[])
        np.testing.assert_allclose(
            outs["jac_ode_x"].full(), exact(t, x, p).full(), rtol=1e-12, atol=1e-9
        )
    # cached: a second loop loads the same library
    assert cp.CasadiLoop(_short("proposed"), "compiled", gain=gain).library == loop.library


def _short(controller):
    """0.4 s with the pulse inside (its edges off the 1 ms grid's round numbers)."""
    return Scenario(
        controller=controller, t_end=0.4, disturbance=DisturbanceSpec(start=0.2, duration=0.01)
    )


def test_breakpoints_split_at_the_pulse():
    assert cp.breakpoints(Scenario()) == pytest.approx([0.0, 2.3, 2.31, 4.0], abs=1e-12)


@pytest.mark.parametrize("controller", ["proposed", "baseline"])
def test_short_run_agrees_with_drake_rk5(gain, controller):
    scenario = _short(controller)
    tight = replace(scenario, engine="compiled" if compiler() else "python")
    tight.simulator.integration_scheme = "runge_kutta5"
    tight.simulator.accuracy = 1e-10
    ref = simulate(tight, gain=gain)
    assert ref.ok
    e_ref = ref.q - ref.q_desired
    for mode in ["interpreted"] + (["compiled"] if compiler() else []):
        loop = cp.CasadiLoop(scenario, mode, gain=gain)
        run = loop.run(torque=True)
        np.testing.assert_allclose(run.t, ref.t, atol=1e-12)
        e = run.q - loop.reference()[0:2]
        assert np.max(np.abs(e - e_ref)) <= 1e-6, mode
        assert run.stats["nsteps"] > 0 and run.stats["nlinsetups"] > 0
        np.testing.assert_allclose(run.tau, ref.tau, rtol=1e-4, atol=1e-3)


def test_no_compiler_is_said(monkeypatch, gain):
    monkeypatch.setattr(cp, "compiler", lambda: None)
    with pytest.raises(CompilerNotFound):
        cp.CasadiLoop(_short("proposed"), "compiled", gain=gain)


def test_a_sweep_has_the_samples_and_rows_of_fjr_sweep(gain):
    config = SweepConfig(3, "proposed", _short("proposed"), Uncertainty.uniform(0.2))
    out = cp.casadi_sweep(3, config, workers=1, mode="interpreted", chunk=2)
    assert out["processes_seen"] == 1 and out["failed"] == 0
    for row in out["rows"]:
        k = row["sample_id"]
        factors = draw_factors(config, k)
        assert row["params"]["factors"] == factors and row["status"] == "ok"
        drake = evaluate(simulate(config.sample_scenario(k, factors), gain=gain))
        for key in ("rms_error", "peak_error_disturbance", "final_error", "l2_gain"):
            assert row["metrics"][key] == pytest.approx(drake[key], rel=1e-4, abs=1e-6), key
