"""The laws' time derivatives along a simulated run, against finite differences of the log."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.analysis.certified import box_usage
from fjr_drake.laws.backstepping import (
    BacksteppingConstants,
    backstepping_torque,
    fictitious_control,
)
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.jet import deriv1, deriv2, jet_array, value
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.diagram import scenario_design
from fjr_drake.sim.simulate import advance, collect, make_simulator, simulate

NOMINAL = ArmParams()


@pytest.fixture(scope="module")
def motion_log(gain):
    """A nominal run without disturbance, logged at 1 ms, up to 1.5 s (inside the motion),
    integrated tightly so that finite differences of the log are accurate."""
    sc = Scenario(t_end=1.5)
    sc.disturbance.shape = "none"
    sc.simulator.integration_scheme = "runge_kutta5"
    sc.simulator.accuracy = 1e-10
    return simulate(sc, gain=gain)


def test_ce_derivatives_match_finite_differences_along_a_run(motion_log, gain):
    """d/dt u_f1 and d2/dt2 u_f1 from jets equal finite differences of u_f1 along the log."""
    r = motion_log
    c = BacksteppingConstants()
    _, diag = backstepping_torque(r.x, r.reference, NOMINAL, gain, c)
    u, du = diag.u_f1, diag.du_f1
    dt = r.t[1] - r.t[0]
    fd1 = (u[:, 2:] - u[:, :-2]) / (2 * dt)
    fd2 = (u[:, 2:] - 2 * u[:, 1:-1] + u[:, :-2]) / dt**2
    # d2 u_f1 from jets, evaluated at the same samples
    q, theta, dq, dtheta = dyn.split_state(r.x)
    a = dyn.link_acceleration(q, dq, theta, NOMINAL)
    da = deriv1(
        dyn.link_acceleration(jet_array(q, dq), jet_array(dq, a), jet_array(theta, dtheta), NOMINAL)
    )
    ref = r.reference
    refs = (
        jet_array(ref[0:2], ref[2:4], ref[4:6]),
        jet_array(ref[2:4], ref[4:6], ref[6:8]),
        jet_array(ref[4:6], ref[6:8], ref[8:10]),
    )
    f = fictitious_control(
        jet_array(q, dq, a), jet_array(dq, a, da), refs, NOMINAL, gain, c.lam, 1.0
    )
    np.testing.assert_allclose(value(f.u_f1), u, rtol=1e-12, atol=1e-12)
    scale1, scale2 = np.max(np.abs(du)), np.max(np.abs(deriv2(f.u_f1)))
    assert scale1 > 1.0 and scale2 > 1.0  # the motion really moves u_f1
    assert np.max(np.abs(fd1 - du[:, 1:-1])) < 1e-4 * scale1
    assert np.max(np.abs(fd2 - deriv2(f.u_f1)[:, 1:-1])) < 1e-3 * scale2


@pytest.mark.parametrize("law", ["ce", "proposed"])
def test_v_of_theorem_1_decreases_along_a_nominal_run(gain, law):
    """V = c_E s^T P s + |e1|^2/2 + |e2|^2/2 (Theorem 1) decreases along a run of the
    nominal plant without disturbance, from a state off the reference, while the states
    stay inside the certified box (there (9) gives dV/dt < 0; the robust terms of the
    proposed law only add negative terms)."""
    sc = Scenario(controller=law, t_end=1.0)
    sc.disturbance.shape = "none"
    sc.simulator.integration_scheme = "runge_kutta5"
    sc.simulator.accuracy = 1e-10
    run = make_simulator(sc, gain=gain)
    plant_context = run.parts.plant.GetMyMutableContextFromRoot(run.simulator.get_mutable_context())
    x0 = dyn.static_equilibrium(np.array([0.05, -0.04]), NOMINAL)
    x0[2:4] += [0.02, -0.03]  # the motors off their equilibrium
    x0[4:8] = [0.5, -0.8, 0.3, 0.2]
    plant_context.SetContinuousState(x0)
    advance(run)
    r = collect(run)
    assert r.ok, r.error
    c = BacksteppingConstants()
    _, diag = backstepping_torque(r.x, r.reference, NOMINAL, gain, c, law)
    s = diag.s
    energy = np.einsum("in,ij,jn->n", s, gain.P, s)
    V = gain.storage_weight(c) * energy + 0.5 * np.sum(diag.e1**2 + diag.e2**2, axis=0)
    box = scenario_design(sc).spec
    usage = box_usage(r.x[1], r.x[4:6], box.q2_range, box.dq_max)
    assert max(usage.values()) <= 1.0  # (9) holds where the run goes
    assert V[0] > 1e-2 and V[-1] < 1e-6 * V[0]
    assert np.all(np.diff(V) <= 1e-12 * V[0]), np.max(np.diff(V))
