"""The signals behind the empirical L2 ratio, on hand-made states (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.analysis.l2gain import empirical_l2_gain, performance_signals
from fjr_drake.design.result import default_design
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

NOMINAL = ArmParams()


def _log(n=40, seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    x = rng.normal(0, 0.5, (8, n))
    reference = rng.normal(0, 0.5, (10, n))
    disturbance = rng.normal(0, 10.0, (2, n))
    return t, x, reference, disturbance


def test_w_is_minus_the_external_torque_on_the_nominal_plant(gain):
    """With no model error the mismatch of (16) vanishes: w = -tau_ext exactly."""
    t, x, ref, dist = _log()
    w, _ = performance_signals(t, x, ref, dist, NOMINAL, NOMINAL, gain, [40, 40])
    np.testing.assert_allclose(w, -dist, rtol=1e-12, atol=1e-9)


def test_w_holds_the_model_mismatch_of_16(gain):
    """On a heavier plant, w = (M ddx1r + C dx1r + G) - (M_hat ddx1r + C_hat dx1r + G_hat)
    - tau_ext (stiffness nominal), written out here from the equations."""
    t, x, ref, dist = _log()
    true = NOMINAL.perturbed(mass=1.2)
    lam = np.array([40.0, 40.0])
    w, _ = performance_signals(t, x, ref, dist, true, NOMINAL, gain, lam)
    for i in range(t.size):
        q, _, dq, _ = dyn.split_state(x[:, i])
        e, de = q - ref[0:2, i], dq - ref[2:4, i]
        dx1r, ddx1r = ref[2:4, i] - lam * e, ref[4:6, i] - lam * de

        def torque(p, q=q, dq=dq, dx1r=dx1r, ddx1r=ddx1r):
            M, C = dyn.mass_matrix(q, p), dyn.coriolis_matrix(q, dq, p)
            return M @ ddx1r + C @ dx1r + dyn.gravity(q, p)

        expected = torque(true) - torque(NOMINAL) - dist[:, i]
        np.testing.assert_allclose(w[:, i], expected, rtol=1e-10, atol=1e-9)


def test_z_is_h_s_plus_d_u_r(gain):
    t, x, ref, dist = _log()
    d = default_design()
    _, z = performance_signals(t, x, ref, dist, NOMINAL, NOMINAL, gain, [40, 40])
    q, _, dq, _ = dyn.split_state(x)
    s = dq - (ref[2:4] - 40.0 * (q - ref[0:2]))
    for i in range(t.size):
        M = dyn.mass_matrix(q[:, i], NOMINAL)
        u_r = (
            -gain.dtd_inv @ np.diag([NOMINAL.k1, NOMINAL.k2]) @ np.linalg.solve(M, gain.P @ s[:, i])
        )
        np.testing.assert_allclose(z[:, i], d.H @ s[:, i] + d.D @ u_r, rtol=1e-10, atol=1e-12)


def test_empirical_gain_of_known_signals():
    t = np.linspace(0.0, 1.0, 1001)
    w = np.vstack([np.sin(7 * t), np.cos(3 * t)])
    assert empirical_l2_gain(t, w, 2.5 * w) == pytest.approx(2.5, rel=1e-12)
    z = np.zeros((3, t.size))
    z[0] = 4.0 * w[0]
    assert empirical_l2_gain(t, w, z) < 4.0  # only part of w's energy reaches z
    assert np.isnan(empirical_l2_gain(t, 0 * w, z))  # no input energy: no ratio
