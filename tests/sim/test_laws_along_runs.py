"""The laws' time derivatives along a simulated run, against finite differences of the log."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.laws.backstepping import (
    BacksteppingConstants,
    backstepping_torque,
    fictitious_control,
)
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.jet import deriv1, deriv2, jet_array, value
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.simulate import simulate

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
