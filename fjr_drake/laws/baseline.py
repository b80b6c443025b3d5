"""The baseline: a "model based dynamic controller", PID + flexible-joint feedforward.

Our reading of the paper (docs/paper.md) fixes it: the motor reference and the
feedforward torque are

    theta_d = q_d + K^-1 (M(q_d) ddq_d + C(q_d, dq_d) dq_d + G(q_d))
    tau_ff  = J ddtheta_d + B dtheta_d + K (theta_d - q_d)

(exact inverse dynamics of (13)-(14) along the desired motion, which needs
q_d up to its 4th derivative), plus a PID on the motor angle error
theta_d - theta. The PID acts on the motor side because that loop is
collocated: a link-side PID through the spring is non-minimum-phase-like and
gives up stability margin for nothing.

Tuning rule (stated, not tuned to lose). The motor loop is a critically
damped PD at bandwidth omega, with the integral corner a decade below:

    Kp = J omega^2,  Kd = 2 J omega - B,  Ki = J omega^3 / 10,

and omega is the value that maximises the damping ratio of the least-damped
mode of the linearised nominal error dynamics at the final pose
(`least_damping_ratio`, `best_omega`): a stiffer motor loop decouples the
undamped link-spring mode from the motor damping, a softer one lets the link
sag, and this picks the best compromise for the baseline. (A triple-pole
rule Kp = 3 J w^2, Kd = 3 J w, Ki = J w^3 was tried first: it ignores the
spring and is unstable above w ~ 55 rad/s, measured.)
"""

import math
from dataclasses import dataclass

import numpy as np

from fjr_drake.laws.reference import split_reference
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.jet import deriv1, deriv2, jet_array, value
from fjr_drake.model.params import ArmParams

__all__ = [
    "BaselineConstants",
    "baseline_torque",
    "best_omega",
    "error_dynamics_matrix",
    "feedforward_torque",
    "least_damping_ratio",
    "motor_reference",
]


@dataclass
class BaselineConstants:
    """PID + feedforward constants."""

    # Motor-loop bandwidth, rad/s: best_omega() of the nominal arm at the final
    # pose (pi, pi/2) gives 52.5 rad/s (least damping ratio 0.165); see module docstring.
    omega: float = 52.5
    # Use the integral term (the I of PID).
    integral: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.omega) and self.omega > 0.0):
            raise ValueError(f"baseline.omega must be > 0, got {self.omega!r}")

    def gains(self, p: ArmParams):
        """(Kp, Kd, Ki) per joint from the critically damped PD rule of the module docstring."""
        J = np.asarray(dyn.motor_inertia(p), float)
        B = np.asarray(dyn.damping(p), float)
        w = self.omega
        ki = J * w**3 / 10.0 if self.integral else np.zeros(J.size)
        return J * w**2, 2.0 * J * w - B, ki


def error_dynamics_matrix(omega: float, p: ArmParams, q, integral: bool = True) -> np.ndarray:
    """A of the linearised nominal error dynamics at rest at pose q.

    State (e, de, eps, deps, int eps), e = q - q_d, eps = theta - theta_d:
        M dde = K (eps - e) - dG/dq e
        J ddeps = -K (eps - e) - B deps - Kp eps - Kd deps - Ki int eps
    """
    q = np.asarray(q, float)
    n = q.size
    M = np.asarray(dyn.mass_matrix(q, p), float)
    K = np.diag(np.asarray(dyn.stiffness(p), float))
    J_inv = np.diag(1.0 / np.asarray(dyn.motor_inertia(p), float))
    B = np.diag(np.asarray(dyn.damping(p), float))
    h = 1e-6
    dG = np.column_stack(
        [
            np.asarray(dyn.gravity(q + h * e, p) - dyn.gravity(q - h * e, p), float) / (2 * h)
            for e in np.eye(n)
        ]
    )
    kp, kd, ki = (np.diag(g) for g in BaselineConstants(omega=omega, integral=integral).gains(p))
    M_inv = np.linalg.inv(M)
    Z, eye = np.zeros((n, n)), np.eye(n)
    return np.block(
        [
            [Z, eye, Z, Z, Z],
            [-M_inv @ (K + dG), Z, M_inv @ K, Z, Z],
            [Z, Z, Z, eye, Z],
            [J_inv @ K, Z, -J_inv @ (K + kp), -J_inv @ (kd + B), -J_inv @ ki],
            [Z, Z, eye, Z, Z],
        ]
    )


def least_damping_ratio(omega: float, p: ArmParams, q) -> float:
    """min over modes of -Re(lambda)/|lambda| (negative: unstable)."""
    ev = np.linalg.eigvals(error_dynamics_matrix(omega, p, q))
    return float(np.min(-ev.real / np.abs(ev)))


def best_omega(p: ArmParams | None = None, q=(math.pi, math.pi / 2), grid=None) -> float:
    """The tuning rule: the bandwidth with the best least damping ratio."""
    p = ArmParams() if p is None else p
    grid = np.geomspace(3.0, 300.0, 400) if grid is None else grid
    ratios = [least_damping_ratio(w, p, q) for w in grid]
    return float(grid[int(np.argmax(ratios))])


def motor_reference(ref, p: ArmParams):
    """(theta_d, dtheta_d, ddtheta_d) from the 10-vector reference, by second-order jets."""
    r = split_reference(ref)
    q_d = jet_array(r[0], r[1], r[2])
    dq_d = jet_array(r[1], r[2], r[3])
    ddq_d = jet_array(r[2], r[3], r[4])
    torque = dyn.inverse_dynamics(q_d, dq_d, dq_d, ddq_d, p)
    theta_d = q_d + dyn.ew(1.0 / dyn.stiffness(p), torque)
    return value(theta_d), deriv1(theta_d), deriv2(theta_d)


def feedforward_torque(ref, p: ArmParams):
    """tau_ff and theta_d, dtheta_d (docs/paper.md, the baseline)."""
    theta_d, dtheta_d, ddtheta_d = motor_reference(ref, p)
    q_d = split_reference(ref)[0]
    tau_ff = (
        dyn.ew(dyn.motor_inertia(p), ddtheta_d)
        + dyn.ew(dyn.damping(p), dtheta_d)
        + dyn.ew(dyn.stiffness(p), theta_d - q_d)
    )
    return tau_ff, theta_d, dtheta_d


def baseline_torque(x, ref, integral_error, p: ArmParams, c: BaselineConstants):
    """PID + feedforward torque, and d/dt of the integral state (theta_d - theta)."""
    _, theta, _, dtheta = dyn.split_state(x)
    tau_ff, theta_d, dtheta_d = feedforward_torque(ref, p)
    kp, kd, ki = c.gains(p)
    err = theta_d - theta
    tau = tau_ff + dyn.ew(kp, err) + dyn.ew(kd, dtheta_d - dtheta) + dyn.ew(ki, integral_error)
    return tau, err
