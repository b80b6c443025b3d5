"""The empirical L2 gain of a logged run, to set beside the certified gamma.

Along a run, the link error obeys (16) with the true plant:

    ds/dt = A s + B1 w + B2 u_r + B2 e1,   A = -M^-1 C, B1 = -M^-1, B2 = M^-1 K,
    w = (M ddx1r + C dx1r + G) - K K_hat^-1 (M_hat ddx1r + C_hat dx1r + G_hat) - tau_ext,

(M, C, G, K true; hats nominal), the model-mismatch signal of (16) plus the
external torque, which enters (13) with the opposite sign to w (B1 = -M^-1).
In the nominal case w = -tau_ext. The performance output is z = H s + D u_r
(8), with u_r the term (10) of the design (`laws.backstepping.performance_output`).
The ratio of one run is a lower bound of the closed loop's L2 gain from w to z,
never the gain itself, and gamma bounds only the subsystem (16) with e1 = 0
(docs/paper.md R8; `fjr l2gain` searches for the worst signal). It is

    sqrt(int ||z||^2 dt / int ||w||^2 dt)

with left Riemann sums on the uniform log (exact for the zero-order-hold pulse).
"""

from __future__ import annotations

import numpy as np

from fjr_drake.laws.backstepping import lambda_vector, performance_output
from fjr_drake.laws.reference import split_reference
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

__all__ = ["empirical_l2_gain", "performance_signals"]


def performance_signals(
    t, x, reference, disturbance, true: ArmParams, nominal: ArmParams, gain, lam
):
    """(w, z) along a logged run, each (n, N). `reference` is (5n, N); `gain` carries the
    design's P, H and D (`HinfGain.from_design`); z is `performance_output`."""
    q, _, dq, _ = dyn.split_state(x)
    q_d, dq_d, ddq_d = split_reference(reference)[0:3]
    lam = np.asarray(lambda_vector(lam, q.shape[0]), float)
    e = q - q_d
    de = dq - dq_d
    dx1r = dq_d - lam[:, None] * e
    # ddx1r needs the link acceleration ddq only through ddq_d - Lambda de: no ddq.
    ddx1r = ddq_d - lam[:, None] * de

    def torque(p):
        return dyn.inverse_dynamics(q, dq, dx1r, ddx1r, p)

    ratio = dyn.stiffness(true) / dyn.stiffness(nominal)
    w = torque(true) - dyn.ew(ratio, torque(nominal)) - np.asarray(disturbance)
    z = performance_output(x, reference, nominal, gain, lam)
    return w, z


def empirical_l2_gain(t, w, z) -> float:
    """sqrt(int ||z||^2 / int ||w||^2), left Riemann sums; nan if w has no energy."""
    dt = np.diff(t)
    wz = float(np.sum(np.sum(np.asarray(z)[:, :-1] ** 2, axis=0) * dt))
    ww = float(np.sum(np.sum(np.asarray(w)[:, :-1] ** 2, axis=0) * dt))
    if not (ww > 0.0 and np.isfinite(ww) and np.isfinite(wz)):
        return float("nan")
    return float(np.sqrt(wz / ww))
