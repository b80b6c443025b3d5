"""The empirical L2 gain of a logged run, to set beside the certified gamma.

Along a run, the link error obeys (16) with the true plant:

    ds/dt = A s + B1 w + B2 u_r + B2 e1,   A = -M^-1 C, B1 = -M^-1, B2 = M^-1 K,
    w = (M ddx1r + C dx1r + G) - K K_hat^-1 (M_hat ddx1r + C_hat dx1r + G_hat) - tau_ext,

(M, C, G, K true; hats nominal), the model-mismatch signal of (16) plus the
external torque, which enters (13) with the opposite sign to w (B1 = -M^-1).
In the nominal case w = -tau_ext. The performance output is z = H s + D u_r
(8), with u_r the controller's own term (10). The empirical gain is

    sqrt(int ||z||^2 dt / int ||w||^2 dt)

with left Riemann sums on the uniform log (exact for the zero-order-hold pulse).
"""

from __future__ import annotations

import numpy as np

from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

__all__ = ["empirical_l2_gain", "performance_signals"]


def performance_signals(
    t, x, reference, disturbance, true: ArmParams, nominal: ArmParams, gain, lam, H, D
):
    """(w, z) along a logged run, each (n, N). `reference` is (10, N)."""
    q, _, dq, _ = dyn.split_state(x)
    q_d, dq_d, ddq_d = reference[0:2], reference[2:4], reference[4:6]
    lam = np.asarray(lam, float)
    e = q - q_d
    de = dq - dq_d
    dx1r = dq_d - lam[:, None] * e
    # ddx1r needs the link acceleration ddq only through ddq_d - Lambda de: no ddq.
    ddx1r = ddq_d - lam[:, None] * de
    s = dq - dx1r

    def torque(p):
        M = dyn.mass_matrix(q, p)
        C = dyn.coriolis_matrix(q, dq, p)
        return dyn.matvec(M, ddx1r) + dyn.matvec(C, dx1r) + dyn.gravity(q, p)

    ratio = dyn.stiffness(true) / dyn.stiffness(nominal)
    w = torque(true) - dyn.ew(ratio, torque(nominal)) - np.asarray(disturbance)
    y = dyn.matvec(dyn.inv2(dyn.mass_matrix(q, nominal)), dyn.matvec(gain.P, s))
    u_r = -dyn.matvec(gain.dtd_inv, dyn.ew(dyn.stiffness(nominal), y))
    z = np.asarray(H) @ s + np.asarray(D) @ u_r
    return w, z


def empirical_l2_gain(t, w, z) -> float:
    """sqrt(int ||z||^2 / int ||w||^2), left Riemann sums; nan if w has no energy."""
    dt = np.diff(t)
    wz = float(np.sum(np.sum(np.asarray(z)[:, :-1] ** 2, axis=0) * dt))
    ww = float(np.sum(np.sum(np.asarray(w)[:, :-1] ** 2, axis=0) * dt))
    if not (ww > 0.0 and np.isfinite(ww) and np.isfinite(wz)):
        return float("nan")
    return float(np.sqrt(wz / ww))
