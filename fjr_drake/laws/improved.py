"""The improved law: the paper's recursive H-infinity design with disturbance observers,
designed for a stated sampling period (issue 12; docs/improved.md has the derivation).
The paper's law (`laws.backstepping`, controller "proposed") is unchanged beside it.

What changes against the paper's law:

1. Two generalised-momentum disturbance observers on the nominal model, one per
   subsystem, estimate the lumped torque that (13) and (14) do not model:

       link:   p = M(q) dq,     dp/dt = K (theta - q) + C^T dq - G + d          (13)
       motor:  p_m = J dtheta,  dp_m/dt = tau - B dtheta - K (theta - q) + d_m   (14)

   (dM/dt = C + C^T for this C), with d = tau_ext + the model error of (13) (M^-1 d is
   the phantom acceleration of the paper's law) and d_m = tau_m + the model error of
   (14). The observer zeta' = (known part of dp/dt) + d_f, d_f = k_f (p - zeta), gives
   the filtered disturbance d_f' = k_f (d - d_f) without an acceleration measurement.

2. The estimate d_hat the law uses follows d_s, the observer's d_f through a second
   first-order filter (k_s), through an asymmetric filter: slowly (k_on) while it moves
   away from a slow linear reference d_ref of d_s (rate k_ref < k_on: where the load was
   before a transient), fast (k_rel) while it moves back towards it, switched smoothly
   on the sign of (d_hat - d_ref) (d_s - d_hat). A linear
   loop that removes a constant load with zero steady error answers a pulse with an
   error that integrates to zero: a kick-back of the same area; the fast release removes
   it, the slow onset still removes a step. The switch is odd in the deviations from the
   load (d_hat, d_ref and d_s all minus the load), so zero-mean noise on d_f leaves the
   estimate unbiased; a switch on the sign of d_hat (d_f - d_hat), towards zero instead
   of towards d_ref, turns the noise into a bias towards zero (of the order of the noise
   of d_f, k_f M times the speed noise) and answers a pulse against the load
   differently from one along it. The second filter keeps the noise the switch sees
   below its width.

3. The estimates enter where the paper's certainty-equivalence terms are:

       u_t = K^-1 (M ddx1r + C dx1r + G - d_hat) + q
       tau = J (d/dt u_f2 - e1 - alpha2 e2) + B dtheta + K (theta - q) - d_hat_m

   and the jets of u_f1 run along the nominal model *with* d_hat (held constant), whose
   link acceleration M^-1 (K (theta - q) - C dq - G + d_hat) is the true one at rest:
   no phantom acceleration. (16) keeps its form, ds/dt = A s + B1 w~ + B2 u_r (+ B2 e1)
   with w~ = -(d - d_hat); the LMI (19) does not change, only its state weight does.

4. The fast direction of the s-loop is compressed inside the law: u_r acts on
   (I + c X)^-1 s, X = B2 (D^T D)^-1 B2^T P, so each s-loop mode lambda becomes
   lambda / (1 + c lambda) < 1/c. The numbers (c, Lambda, the alphas, the observer
   rates, the LMI's state weight) come from the sampling period by the rule of
   `design.period` (`improved_gains`): `ImprovedConstants` holds its inputs,
   `ImprovedGains` its result.

5. No robust terms of III.C: the observers estimate the mismatch those terms bound.

`improved_law` is a pure function of the measured state, the reference and the
controller state z = [zeta (2), d_hat (2), zeta_m (2), d_hat_m (2), d_ref (2),
d_ref_m (2)], generic over
float, AutoDiffXd, Expression, Jet and numpy batches, and traceable by `codegen`
(straight-line arithmetic: +, -, *, /, sqrt and the jets' sin, cos).
"""

# No `from __future__ import annotations`: Drake's YAML loader needs the field types
# of ImprovedConstants as objects.
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from fjr_drake.laws.backstepping import HinfGain, link_errors
from fjr_drake.laws.reference import split_reference
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.jet import deriv1, deriv2, jet_array, value
from fjr_drake.model.params import ArmParams

__all__ = [
    "IMPROVED_STATE_SIZE",
    "LMI_RULES",
    "ImprovedConstants",
    "ImprovedDiagnostics",
    "ImprovedFictitiousControl",
    "ImprovedGains",
    "asymmetric_rate",
    "improved_fictitious_control",
    "improved_law",
    "improved_state_size",
    "initial_observer_state",
    "storage_weight",
]

#: Entries of the controller state z = [zeta, d_hat, zeta_m, d_hat_m, d_ref, d_ref_m, d_s,
#: d_s_m] on the paper's arm (n entries each: `improved_state_size`).
IMPROVED_STATE_SIZE = 16


def improved_state_size(n: int) -> int:
    """Entries of the controller state z of an n-joint arm: 8 n."""
    return 8 * n


#: How the s-loop is fitted to the period (`ImprovedConstants.lmi_rule`).
LMI_RULES = ("compress", "rate_bound")


@dataclass
class ImprovedConstants:
    """The inputs of the period rule (`design.period.improved_gains`), each with its reason.

    T_d = max(T, MIN_DESIGN_PERIOD = 1 ms) (T = 0, a continuous run: 1 ms) and
    omega_max = PERIOD_MARGIN / T_d (beta = 0.75: 750 1/s at 1 kHz) bound every rate;
    the loops are then ordered as a cascade, each a stated factor below the one it
    rides on (values at 1 kHz):

        motor loops, observers  alpha = k_f = k_rel = alpha_ratio omega_max   (300 1/s)
        s-loop, fastest mode    <= 1/c = s_loop_ratio omega_max               (250 1/s)
        s-loop, slow mode       >= rho Lambda at the operating pose            (80 1/s)
        e-loop                  Lambda = min(lam_max, 1 / (2 rho c))           (20 1/s)
        estimate onset          k_on = onset_ratio Lambda                      (20 1/s)
        estimate's reference    k_ref = reference_ratio k_on                   (2 1/s)
        second filter on d_f    k_s = smooth_ratio alpha                       (300 1/s)

    The state weight h of the H-infinity design is the smallest h >= 10 (the paper's)
    that gives the slow s-loop mode its rho Lambda (29.95 at 1 kHz).
    """

    # s, the sampling period the law is designed for. 0: the scenario's
    # realism.control_period, and for a continuous scenario MIN_DESIGN_PERIOD (1 ms),
    # so that a continuous run tests the law a 1 kHz controller would deploy.
    period: float = 0.0
    # alpha1 = alpha2 = alpha_ratio * omega_max: the e1, e2 loops (eigenvalues about
    # -alpha +- 1j), alpha T_d = 0.3. The paper's law got its motor-loop stiffness under
    # stiffness error from the boundary layer of its robust term (J rho2 / eps2), which
    # this law drops; with 0.2 (the paper's 150 1/s at 1 kHz) the heavy, soft corners
    # ring: mass x1.2 / stiffness x0.8 counts 2 oscillations and mass x1.5 / stiffness
    # x0.5 9, against 0 and 3 with 0.4 (scripts/improved_ablation.py).
    alpha_ratio: float = 0.4
    # k_f = filter_ratio * alpha: the bandwidth of the momentum observers' filtered
    # disturbance d_f; k_rel = release_ratio * alpha: the fast side of the asymmetric
    # estimate (moving back towards its reference). After a pulse the estimate is
    # released in about 1/k_f + 1/k_rel, which must be short against the e-loop's
    # 1/Lambda, or the release acts as a kick-back: with both at 150 1/s the corners mass
    # x1.2 / stiffness x0.8 and mass x1.5 / stiffness x0.5 count 2 and 5 oscillations,
    # with 300 1/s 0 and 3 (scripts/improved_ablation.py). As fast as the motor loop, no
    # faster: the velocity-noise gain k_f M turns 1e-3 rad/s of speed noise into 0.1 to
    # 0.3 N m of d_f.
    filter_ratio: float = 1.0
    release_ratio: float = 1.0
    # 1/c = s_loop_ratio * omega_max: the cap of the compressed s-loop, 1/1.2 of alpha:
    # the motor loops that realise the fictitious control u_f1 stay faster than every
    # mode of the s-loop they drive (the cascade order of backstepping). With 1/c =
    # omega_max (above alpha), 46 of 1000 samples of the +-50 % sweep (seed 0) ask for
    # more than 300 N m (light arms, heavy motors), with omega_max / 3, 1
    # (docs/improved.md).
    s_loop_ratio: float = 1.0 / 3.0
    # rho: the slow s-loop mode (the heavy joint's direction of P) must be >= rho Lambda.
    # With the true plant's gain ratio r = (k/k_hat) / (m/m_hat), the e and s loops give
    # e'' + r (Lambda + w) e' + r w Lambda e = 0 at rest (w the slow s-mode), damping
    # zeta = sqrt(r) (1 + rho) / (2 sqrt(rho)) for w = rho Lambda. The paper's P has
    # w = 44.6 1/s at q2 = pi/2 (rho ~ 1 at its Lambda = 40; zeta = sqrt(r) = 0.58 at
    # r = 1/3, the +-50 % corner mass x1.5, stiffness x0.5); rho = 4 gives zeta >= 0.72
    # down to r = 1/3. Measured with rho = 1 (h = 10): that corner counts 5 oscillations
    # (3 with rho = 4), and 62 of 1000 samples of the +-50 % sweep (seed 0) more than 2,
    # against 12.
    rho: float = 4.0
    # Lambda = min(lam_max, 1 / (2 rho c)): the slowest loop, e' = -Lambda e + s. lam_max
    # = 20 1/s: after the paper's pulse (~0.08 rad) the error is within 1e-3 rad after
    # ln(80) / Lambda = 0.22 s < 0.3 s; the second term keeps rho Lambda at most half the
    # s-loop cap at long periods.
    lam_max: float = 20.0
    # The pose q2 (rad) at which the slow s-loop mode is fitted: the paper's final pose,
    # where the arm is held and loaded.
    operating_q2: float = math.pi / 2
    # k_on = onset_ratio * Lambda: the slow side (moving away from d_ref) of the estimate. A
    # step is removed like exp(-k_on t) (0.33 rad, the paper's offset for 100 N m, falls
    # below 1e-3 rad after ln(330) / 20 = 0.29 s), and a 10 ms pulse is mostly left to
    # the H-infinity loop (d_hat reaches 1 - exp(-k_on 0.01) = 18 % of it).
    onset_ratio: float = 1.0
    # k_ref = reference_ratio * k_on: the rate of the linear reference d_ref that the
    # estimate is released towards (where the load was before a transient). Below 1, so
    # that a pulse moves d_hat (onset) more than d_ref and is released: a 10 ms pulse
    # moves d_ref by 1 - exp(-k_ref 0.01) = 2 % of it. Measured (docs/improved.md): with
    # 0.25 the corners mass x1.2 / stiffness x0.8 of +-20 % count 2 oscillations, with 0.1
    # none (continuous, and at 1 kHz with 1e-2 rad/s of speed noise); 0.25 does better on
    # the +-50 % sweep of seed 0 (999 of 1000 against 987), 0.1 is kept for the corners.
    reference_ratio: float = 0.1
    # k_s = smooth_ratio * alpha: a second filter on the observers' output, d_s' = k_s
    # (d_f - d_s), which the estimate and its reference follow. d_f passes the speed
    # noise with the gain k_f M (white, 2 N m at 1e-2 rad/s on the first link); the
    # switch of the estimate must see the noise well below its width, or the noise picks
    # onset and release at random: without it, at 1 kHz with 1e-2 rad/s and one sample of
    # delay, the corner targets hold at 4 of the 16 corners (3 oscillations), with it at
    # 16 (docs/improved.md). 0: none (d_s = d_f).
    smooth_ratio: float = 1.0
    # N m, the width w of the smooth switch between onset and release: sigma =
    # (1 - x / sqrt(x^2 + w^4)) / 2 with x = (d_hat - d_ref) (d_s - d_hat). 1 N m: 1 %
    # of the loads of interest; with 3 N m, 78 of 1000 samples of the +-50 % sweep (seed
    # 0) count more than 2 oscillations, against 12.
    # On another arm the rule scales it with the arm's torques (`design.tuning.torque_scale`).
    switch_width: float = 1.0
    # c_E of V (0: auto = 1 / lambda_max(D^T D)), as in the paper's law.
    storage_weight: float = 0.0
    # How the s-loop is fitted to the period (one of LMI_RULES). "compress" (default):
    # the LMI design (19) with H = [h I; 0] (h by the rule above; D, gamma, speed box the
    # paper's), and u_r acting on (I + c X)^-1 s. "rate_bound": no compression, the LMI
    # design whose fastest s-loop mode is <= omega_max (a lower state weight; its slow
    # modes are then 6 to 16 1/s and it misses targets: docs/improved.md).
    lmi_rule: str = "compress"
    # A design file (`fjr lmi --period T [--arm FILE] --out FILE`) for the "compress" rule's
    # state weight, used instead of solving it: its H gives h (and its P the slow mode).
    # On another arm than the paper's the loader writes the rule's own design here (cached,
    # so that worker processes do not solve it again); empty: solved by the rule.
    design: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.design, str):
            raise ValueError(f"improved.design must be a design file's path, got {self.design!r}")
        if not (math.isfinite(self.period) and self.period >= 0.0):
            raise ValueError(f"improved.period must be >= 0 s (0: auto), got {self.period!r}")
        for name in (
            "alpha_ratio",
            "filter_ratio",
            "release_ratio",
            "s_loop_ratio",
            "rho",
            "lam_max",
            "onset_ratio",
            "reference_ratio",
            "switch_width",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"improved.{name} must be > 0, got {v!r}")
        if not (math.isfinite(self.smooth_ratio) and self.smooth_ratio >= 0.0):
            raise ValueError(
                f"improved.smooth_ratio must be >= 0 (0: none), got {self.smooth_ratio!r}"
            )
        if not math.isfinite(self.operating_q2):
            raise ValueError(f"improved.operating_q2 must be finite, got {self.operating_q2!r}")
        if self.lmi_rule not in LMI_RULES:
            raise ValueError(f"improved.lmi_rule must be one of {LMI_RULES}, got {self.lmi_rule!r}")
        if not (math.isfinite(self.storage_weight) and self.storage_weight >= 0.0):
            raise ValueError(f"improved.storage_weight must be >= 0, got {self.storage_weight!r}")


@dataclass(frozen=True)
class ImprovedGains:
    """The resolved numbers of the law (1/s unless stated): `design.period.improved_gains`."""

    design_period: float  # s, T_d
    omega_max: float  # beta / T_d
    lam: tuple[float, float]  # Lambda
    alpha1: float
    alpha2: float
    k_filter: float  # k_f, the observers' bandwidth
    k_release: float  # k_rel, the estimate's fast side (moving back towards d_ref)
    k_onset: float  # k_on, its slow side (moving away from d_ref)
    k_reference: float  # k_ref, the rate of the estimate's reference d_ref
    k_smooth: float  # k_s, the second filter on the observers' output (0: none)
    switch_width: float  # N m
    storage_weight: float  # c_E (0: auto)
    compression: float  # s, c of the s-loop compression; 0: none
    lmi_rule: str  # one of LMI_RULES
    state_weight: float  # h of the "compress" design (0 for "rate_bound")


class ImprovedFictitiousControl(NamedTuple):
    """u_f1 = u_t + u_r of the improved law and what it is built from (n-vectors)."""

    u_f1: Any  # rad, the fictitious motor angle
    u_r: Any  # rad, the compressed H-infinity term
    s: Any  # rad/s, s = de + Lambda e
    e: Any  # rad, e = q - q_d
    coupling: Any  # rad/s, 2 c_E B2^T P s, the backstepping cross term of (3)


class ImprovedDiagnostics(NamedTuple):
    """The intermediate signals of one evaluation of the improved law (n-vectors)."""

    s: Any  # rad/s, the link error of (16)
    e1: Any  # rad, theta - u_f1
    e2: Any  # rad/s, dtheta - u_f2
    u_f1: Any  # rad
    u_f2: Any  # rad/s
    du_f1: Any  # rad/s, d/dt u_f1 along the nominal model with d_hat held
    du_f2: Any  # rad/s^2, d/dt u_f2 along the same model
    u_r: Any  # rad, the compressed H-infinity term of u_f1
    d_f: Any  # N m, filtered link-side disturbance (momentum observer)
    d_hat: Any  # N m, link-side estimate used in u_t and the jets
    d_f_m: Any  # N m, filtered motor-side disturbance
    d_hat_m: Any  # N m, motor-side estimate used in tau


def storage_weight(gain: HinfGain, gains: ImprovedGains) -> float:
    """c_E of V: `gains.storage_weight`, or 1 / lambda_max(D^T D) (the paper's law's auto)."""
    if gains.storage_weight > 0.0:
        return gains.storage_weight
    return float(np.min(np.linalg.eigvalsh(gain.dtd_inv)))


def asymmetric_rate(d_hat, d_f, d_ref, g: ImprovedGains):
    """d/dt d_hat = k (d_f - d_hat), k = k_on while d_hat moves away from its reference
    d_ref, k_rel while it moves back towards it.

    Per joint, x = (d_hat - d_ref) (d_f - d_hat) < 0 means the estimate is moving towards
    d_ref (it has overshot the load, as after a pulse); sigma = (1 - x / sqrt(x^2 + w^4))
    / 2 switches smoothly. x is odd in the deviations of d_hat, d_f and d_ref from the
    load, so zero-mean noise on d_f does not bias d_hat (module docstring)."""
    nu = d_f - d_hat
    x = (d_hat - d_ref) * nu
    w4 = g.switch_width**4
    sigma = 0.5 * (1.0 - x / dyn.sqrt(x * x + w4))
    k = g.k_onset + (g.k_release - g.k_onset) * sigma
    return k * nu


def _smoothed(d_f, d_s, g: ImprovedGains):
    """(the smoothed observer output, its rate): d_s and k_s (d_f - d_s), or d_f itself
    (and a zero rate) without the second filter."""
    if g.k_smooth == 0.0:
        return d_f, 0.0 * d_s
    return d_s, g.k_smooth * (d_f - d_s)


def improved_fictitious_control(
    q, dq, ref, d_hat, p: ArmParams, gain: HinfGain, lam, c_e, compression=0.0
) -> ImprovedFictitiousControl:
    """u_f1 = u_t + u_r with the link estimate in u_t and the compressed u_r.

    Any scalar type and batches; with Jet inputs it returns u_f1 with its time
    derivatives. `ref` is (q_d, dq_d, ddq_d); `d_hat` is held constant in the jets."""
    e, s, dx1r, ddx1r, terms = link_errors(q, dq, ref, p, lam)
    m_inv = terms.mass_inverse()
    k = dyn.stiffness(p)
    y = dyn.matvec(m_inv, dyn.matvec(gain.P, s))  # M^-1 P s: B2^T P s = K y
    n = len(q)
    if compression > 0.0:
        # the s-loop matrix X = B2 (D^T D)^-1 B2^T P; u_r acts on (I + c X)^-1 s, so that
        # every s-loop mode lambda becomes lambda / (1 + c lambda) < 1 / c
        K = dyn.stiffness_matrix(p)
        b2 = dyn.matmul(m_inv, K)
        b2t = dyn.matmul(K, m_inv)
        X = dyn.matmul(dyn.matmul(b2, gain.dtd_inv), dyn.matmul(b2t, gain.P))
        c = compression
        eye_cx = dyn.matrix(
            [[1.0 + c * X[i, j] if i == j else c * X[i, j] for j in range(n)] for i in range(n)]
        )
        y_r = dyn.matvec(m_inv, dyn.matvec(gain.P, dyn.matvec(dyn.inverse(eye_cx), s)))
    else:
        y_r = y
    torque = terms.inverse_dynamics(dx1r, ddx1r)
    torque = dyn.vec(*(torque[i] - d_hat[i] for i in range(n)))  # entry by entry: batches
    u_t = dyn.ew(1.0 / k, torque) + q
    u_r = -dyn.matvec(gain.dtd_inv, dyn.ew(k, y_r))
    return ImprovedFictitiousControl(u_t + u_r, u_r, s, e, dyn.ew(2.0 * c_e * k, y))


def initial_observer_state(x, p: ArmParams, g: ImprovedGains):
    """z at start from the first measurement `x` of an arm at rest (bumpless start).

    The link estimate starts at the static residual of the nominal model, d_hat(0) =
    G(q) - K (theta - q) (the torque that (13) misses at rest), with zeta set so that
    d_f(0) = d_hat(0); the motor estimate starts at 0 (the torque that held the motors
    before the start is not known) with d_f_m(0) = 0. Then u_f1(0) = theta(0) at rest on
    the reference: the law starts with e1 = 0 instead of kicking the motors towards the
    nominal deflection K^-1 G. The references start at the estimates."""
    q, theta, dq, dtheta = dyn.split_state(x)
    d0 = dyn.gravity(q, p) - dyn.ew(dyn.stiffness(p), theta - q)
    zeta = dyn.matvec(dyn.mass_matrix(q, p), dq) - d0 / g.k_filter
    zeta_m = dyn.ew(dyn.motor_inertia(p), dtheta)
    zero = 0.0 * zeta_m
    return np.concatenate([zeta, d0, zeta_m, zero, d0, zero, d0, zero])


def improved_law(
    x, ref, z, p: ArmParams, gain: HinfGain, g: ImprovedGains, tau_applied=None, weight=1.0
):
    """Motor torque, d/dt z and diagnostics of the improved law.

    Parameters
    ----------
    x : the measured 4n-vector state; ref : the 5n-vector (q_d .. d4q_d); z : the
        8n-vector controller state [zeta, d_hat, zeta_m, d_hat_m, d_ref, d_ref_m, d_s, d_s_m].
        Any scalar type, batches.
    p : the controller's nominal model; gain : P and (D^T D)^-1 of the rule's design
        (`design.period.improved_gain`); g : the rule's numbers (`ImprovedGains`).
    tau_applied : the torque the motor receives (e.g. the held, saturated torque of a
        sampled-data loop), which the motor observer integrates, blended as
        tau + weight (tau_applied - tau); None: the law's own torque (a continuous loop).

    Returns
    -------
    (tau, zdot, ImprovedDiagnostics)
    """
    q, theta, dq, dtheta = dyn.split_state(x)
    r = split_reference(ref)
    z = np.asarray(z)
    n = len(q)
    zeta, d_hat, zeta_m, d_hat_m, d_ref, d_ref_m, d_s, d_s_m = (
        z[k * n : (k + 1) * n] for k in range(8)
    )
    k = dyn.stiffness(p)
    J = dyn.motor_inertia(p)
    B = dyn.damping(p)
    spring = dyn.ew(k, theta - q)

    # Link momentum observer: d_f = k_f (M dq - zeta), zeta' = K (theta - q) + C^T dq - G + d_f.
    momentum, known_rate = dyn.momentum_terms(q, dq, p)
    d_f = g.k_filter * (momentum - zeta)
    dzeta = spring + known_rate - dyn.gravity(q, p) + d_f
    d_s, dd_s = _smoothed(d_f, d_s, g)
    dd_hat = asymmetric_rate(d_hat, d_s, d_ref, g)
    dd_ref = g.k_reference * (d_s - d_ref)

    # Jets of u_f1 along the nominal model with the load estimate (held constant).
    a = dyn.link_acceleration(q, dq, theta, p, d_hat)
    da = deriv1(
        dyn.link_acceleration(
            jet_array(q, dq), jet_array(dq, a), jet_array(theta, dtheta), p, d_hat
        )
    )
    ref_jets = (
        jet_array(r[0], r[1], r[2]),
        jet_array(r[1], r[2], r[3]),
        jet_array(r[2], r[3], r[4]),
    )
    f = improved_fictitious_control(
        jet_array(q, dq, a), jet_array(dq, a, da), ref_jets, d_hat, p, gain, g.lam,
        storage_weight(gain, g), g.compression,
    )  # fmt: skip
    u_f1, du_f1, ddu_f1 = value(f.u_f1), deriv1(f.u_f1), deriv2(f.u_f1)

    # Theorem 1 (certainty equivalence), with the motor estimate in tau.
    e1 = theta - u_f1
    de1 = dtheta - du_f1
    u_f2 = du_f1 - value(f.coupling) - g.alpha1 * e1
    du_f2 = ddu_f1 - deriv1(f.coupling) - g.alpha1 * de1
    e2 = dtheta - u_f2
    tau = dyn.ew(J, du_f2 - e1 - g.alpha2 * e2) + dyn.ew(B, dtheta) + spring - d_hat_m

    # Motor momentum observer, on the torque the motor receives.
    used = tau
    if tau_applied is not None:
        used = tau + dyn.smul(weight, np.asarray(tau_applied) - tau)
    d_f_m = g.k_filter * (dyn.ew(J, dtheta) - zeta_m)
    dzeta_m = used - dyn.ew(B, dtheta) - spring + d_f_m
    d_s_m, dd_s_m = _smoothed(d_f_m, d_s_m, g)
    dd_hat_m = asymmetric_rate(d_hat_m, d_s_m, d_ref_m, g)
    dd_ref_m = g.k_reference * (d_s_m - d_ref_m)

    zdot = np.concatenate([dzeta, dd_hat, dzeta_m, dd_hat_m, dd_ref, dd_ref_m, dd_s, dd_s_m])
    diagnostics = ImprovedDiagnostics(
        s=value(f.s), e1=e1, e2=e2, u_f1=u_f1, u_f2=u_f2, du_f1=du_f1, du_f2=du_f2,
        u_r=value(f.u_r), d_f=d_f, d_hat=d_hat, d_f_m=d_f_m, d_hat_m=d_hat_m,
    )  # fmt: skip
    return tau, zdot, diagnostics
