"""The discrete-time controller a drive runs: one step per sample, a pure function.

Whenever a scenario samples its controller (`realism.control_period` T > 0), every law
runs as the discrete-time system below, and nothing inside the controller integrates
between samples. At the sample t_k = k T the drive reads the measurement y_k (encoder
counts and, with `speed: sensor`, speed sensors) and the reference r_k, and

    x_k      = [angles_k, speeds_k]                          the state the law sees
    tau_k    = law(x_k, r_k, z_k)                            its torque (clipped to the limit)
    u_k      = tau_k (delay 0) or tau_{k-1} (delay 1)        held on [t_k, t_k+1)
    z_k+1    = z_k + T f(x_k, r_k, z_k, u_k)                 the law's own state

The discretisation of the law's state is the explicit rectangle rule (forward Euler) of
its continuous equations, with the values of the sample t_k and the torque actually held
over [t_k, t_k+1) (exact for that torque's contribution: it is constant over the period):

- the improved law's momentum observers and estimates (`laws.improved`), whose rates are
  all <= 0.3 / T by its period rule, so that |1 - rate T| <= 1 and every discrete pole
  stays inside the unit circle (the rule designs for max(T, 1 ms));
- the baseline's integral of theta_d - theta: I_k+1 = I_k + T (theta_d,k - theta_k),
  the sum a digital PID keeps;
- the paper's laws (proposed, ce, paper_robust) have no state: tau_k = f(x_k, r_k).

The speeds (`Sampling.speed`):

- "sensor": the measured speeds, as y_k gives them;
- "difference": the backward difference of the (quantised) angles,
  (a_k - a_k-1) / T, through a first-order low-pass filter of cutoff `speed_filter`
  (1/s; 0: no filter), discretised exactly for a sampled input:
  v_k = v_k-1 + beta (diff_k - v_k-1), beta = 1 - exp(-speed_filter T).
  The difference itself lags by T/2 and quantises the speed to steps of
  resolution / T (0.048 rad/s for a 2^17-count encoder at 1 kHz).

The delay (`Sampling.delay_samples`): 0, the torque computed from y_k is applied from
t_k (an instantaneous computation); 1, from t_k+1 (a drive that computes during the
period and writes its output at the next sample). With one sample of delay the torque
computed at t_k is the one of t_k+1, so (`Sampling.predict`, the default) the law is
evaluated at the state and the reference predicted for t_k+1:

    x_k+1|k = x_k + T/2 (f(x_k, u_k) + f(x_k + T f(x_k, u_k), u_k))     (Heun's rule)
    r_k+1|k = the reference's Taylor series from r_k (its derivatives 1 to 4)

with f the nominal model (13)-(14) under the torque u_k already held over [t_k, t_k+1)
(and, for the improved law, its load estimates as the model's loads); its state is
still updated from the sample x_k itself. Without the prediction the delay adds a
phase lag of omega T at every frequency, and the improved law's 1 kHz design is
unstable at the path's start (linearised at rest: spectral radius 1.037).

The torque limit (`Sampling.torque_limit`) is the drive's: the controller clips its
output, and so the torque its motor observer integrates is the one the motor receives.

The controller's state w is one vector (`StateLayout`): the previous angles and the
filtered speeds (difference only), the law's state, the torque waiting for its sample
(delay 1) and the torque held over the current period (its output). `initial_state`
sets it from the first measurement (the arm at rest: zero speeds), so that the first
step at t_0 continues it without a jump; `discrete_step` is one sample. Both are generic
over float, AutoDiffXd, numpy batches and the tracer (`codegen.tape.Sym`), which turns
them into the compiled step of the Drake wrapper and into the C a drive runs
(`fjr export`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from fjr_drake.laws.backstepping import (
    LAWS,
    BacksteppingConstants,
    HinfGain,
    backstepping_torque,
)
from fjr_drake.laws.baseline import BaselineConstants, baseline_torque
from fjr_drake.laws.improved import (
    ImprovedGains,
    improved_law,
    improved_state_size,
    initial_observer_state,
)
from fjr_drake.laws.reference import split_reference
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

__all__ = [
    "DELAYS",
    "SPEED_SOURCES",
    "DiscreteLaw",
    "Sampling",
    "StateLayout",
    "clip",
    "discrete_step",
    "initial_state",
    "measurement_size",
    "state_layout",
]

#: Where the law's speeds come from (`Sampling.speed`).
SPEED_SOURCES = ("sensor", "difference")
#: Samples between a measurement and the torque computed from it (`Sampling.delay_samples`).
DELAYS = (0, 1)


@dataclass(frozen=True)
class Sampling:
    """How the drive samples: the period, the speed source, the delay and its torque limit."""

    period: float  # s, T
    speed: str = "sensor"  # one of SPEED_SOURCES
    speed_filter: float = 0.0  # 1/s, cutoff of the filter on the angle difference; 0: none
    delay_samples: int = 0  # one of DELAYS
    torque_limit: tuple[float, ...] = ()  # N m per joint; (): unlimited (.inf: that joint)
    # with delay_samples 1: evaluate the law at the state and reference predicted for
    # the sample its torque is applied at (module docstring); False: at the sample's own
    predict: bool = True
    # speed "difference": the speed estimate carries the model's acceleration
    speed_model: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period) and self.period > 0.0):
            raise ValueError(f"the sampling period must be > 0 s, got {self.period!r}")
        if self.speed not in SPEED_SOURCES:
            raise ValueError(f"speed must be one of {SPEED_SOURCES}, got {self.speed!r}")
        if not (math.isfinite(self.speed_filter) and self.speed_filter >= 0.0):
            raise ValueError(f"speed_filter must be >= 0 1/s, got {self.speed_filter!r}")
        if self.delay_samples not in DELAYS:
            raise ValueError(f"delay_samples must be one of {DELAYS}, got {self.delay_samples!r}")
        object.__setattr__(self, "torque_limit", tuple(float(v) for v in self.torque_limit))

    @property
    def filter_gain(self) -> float:
        """beta of the speed filter (1: no filter)."""
        if self.speed_filter == 0.0:
            return 1.0
        return -math.expm1(-self.speed_filter * self.period)


@dataclass(frozen=True)
class DiscreteLaw:
    """A law as a drive runs it: which law, its nominal model, its constants, its gain.

    `constants` are the law's: `BacksteppingConstants` (proposed, ce, paper_robust),
    `BaselineConstants`, or the improved law's resolved `ImprovedGains`; `gain` the
    H-infinity design's (None for the baseline)."""

    controller: str
    nominal: ArmParams
    constants: Any
    gain: HinfGain | None
    sampling: Sampling

    def __post_init__(self) -> None:
        expected = {"baseline": BaselineConstants, "improved": ImprovedGains}.get(
            self.controller, BacksteppingConstants
        )
        if self.controller not in (*LAWS, "baseline", "improved"):
            raise ValueError(f"unknown controller {self.controller!r}")
        if not isinstance(self.constants, expected):
            raise TypeError(
                f"the {self.controller} law needs {expected.__name__}, "
                f"got {type(self.constants).__name__}"
            )
        if self.controller != "baseline" and self.gain is None:
            raise ValueError(f"the {self.controller} law needs its H-infinity gain")
        limit = self.sampling.torque_limit
        if limit and len(limit) != self.n_joints:
            raise ValueError(
                f"torque_limit must have one value per joint ({self.n_joints}), got {limit!r}"
            )

    @property
    def n_joints(self) -> int:
        return len(dyn.stiffness(self.nominal))


class StateLayout(NamedTuple):
    """Where each part of the controller state w lives (slices of w)."""

    angles: slice  # the previous sample's angles (speed "difference"; else empty)
    speeds: slice  # the filtered speeds (speed "difference" with a filter; else empty)
    law: slice  # the law's own state (observers, integral; else empty)
    pending: slice  # the torque computed at the last sample, applied at this one (delay 1)
    held: slice  # the torque held over the current period (the output)
    size: int


def _law_state_size(law: DiscreteLaw) -> int:
    if law.controller == "improved":
        return improved_state_size(law.n_joints)  # the observers, estimates, references
    if law.controller == "baseline":
        return law.n_joints  # the integral of theta_d - theta
    return 0


def state_layout(law: DiscreteLaw) -> StateLayout:
    """The layout of the controller state of `law` (see `StateLayout`)."""
    nj, s = law.n_joints, law.sampling
    sizes = (
        2 * nj if s.speed == "difference" else 0,
        2 * nj if s.speed == "difference" else 0,
        _law_state_size(law),
        nj if s.delay_samples == 1 else 0,
        nj,
    )
    start, parts = 0, []
    for size in sizes:
        parts.append(slice(start, start + size))
        start += size
    return StateLayout(*parts, size=start)


def measurement_size(law: DiscreteLaw) -> int:
    """Entries of y: the angles [q, theta] (speed "difference"), or the angles and the
    speeds [q, theta, dq, dtheta] (speed "sensor"), in the state's order."""
    return 2 * law.n_joints if law.sampling.speed == "difference" else 4 * law.n_joints


def clip(x, lo, hi):
    """min(max(x, lo), hi) for every scalar type (the tracer emits C99's fmin, fmax)."""
    if hasattr(x, "clip_to"):
        return x.clip_to(lo, hi)
    if isinstance(x, np.ndarray):
        return np.clip(x, lo, hi)
    return min(max(x, lo), hi)


def _limited(law: DiscreteLaw, tau):
    """The torque the drive can deliver: each joint clipped to its (finite) limit."""
    limit = law.sampling.torque_limit
    if not limit:
        return tau
    return np.array([tau[i] if math.isinf(v) else clip(tau[i], -v, v) for i, v in enumerate(limit)])


def _cat(*parts):
    """One vector of the parts (object arrays of any scalar type, or batches)."""
    parts = [np.asarray(p) for p in parts if len(p)]
    return np.concatenate(parts) if parts else np.zeros(0)


def _law(law: DiscreteLaw, x, ref, z):
    """(tau, dz/dt with the law's own torque, the slice of dz/dt that integrates the
    applied torque with coefficient 1: the improved law's motor observer)."""
    c, p, nj = law.constants, law.nominal, law.n_joints
    if law.controller == "improved":
        tau, zdot, _ = improved_law(x, ref, z, p, law.gain, c)
        return tau, zdot, slice(2 * nj, 3 * nj)
    if law.controller == "baseline":
        tau, err = baseline_torque(x, ref, z, p, c)
        return tau, err, slice(0, 0)
    tau, _ = backstepping_torque(x, ref, p, law.gain, c, law.controller)
    return tau, np.zeros(0), slice(0, 0)


def _loads(law: DiscreteLaw, z):
    """The loads the law's model carries (link side, motor side): the improved law's
    estimates d_hat, d_hat_m; none for the others."""
    if law.controller != "improved":
        return None, None
    nj = law.n_joints
    return z[nj : 2 * nj], z[3 * nj : 4 * nj]


def _predict(law: DiscreteLaw, x, u, z):
    """x_k+1|k: the nominal model advanced one period from x_k under the held torque u
    (Heun's rule), with the law's load estimates."""
    ext, ext_m = _loads(law, z)
    T = law.sampling.period
    f0 = dyn.state_derivative(x, u, law.nominal, ext, ext_m)
    f1 = dyn.state_derivative(x + T * f0, u, law.nominal, ext, ext_m)
    return x + (0.5 * T) * (f0 + f1)


def _advance_reference(ref, period: float):
    """r_k+1|k: q_d and its derivatives one period on, by their Taylor series from r_k
    (exact for a trajectory whose 5th derivative is zero)."""
    r = split_reference(ref)
    out = []
    for i in range(len(r)):
        term = r[i]
        for j in range(i + 1, len(r)):
            term = term + (period ** (j - i) / math.factorial(j - i)) * r[j]
        out.append(term)
    return _cat(*out)


def _initial_law_state(law: DiscreteLaw, x):
    if law.controller == "improved":
        return initial_observer_state(x, law.nominal, law.constants)
    if law.controller == "baseline":
        return 0.0 * np.asarray(x)[: law.n_joints]
    return np.zeros(0)


def _sensed(law: DiscreteLaw, y, w, layout: StateLayout):
    """(x_k, the new previous angles, the new speed estimates) from y_k and w_k."""
    n = 2 * law.n_joints
    y = np.asarray(y)
    angles = y[:n]
    s = law.sampling
    if s.speed == "sensor":
        return _cat(angles, y[n : 2 * n]), np.zeros(0), np.zeros(0)
    w = np.asarray(w)
    previous_angles, previous = w[layout.angles], w[layout.speeds]
    difference = (angles - previous_angles) * (1.0 / s.period)
    beta = s.filter_gain
    speeds = (1.0 - beta) * previous + beta * difference
    if s.speed_model:
        # the model's acceleration at t_k-1 under the torque held over [t_k-1, t_k) (and the
        # law's load estimates): the difference is the mean speed over the period, the
        # speed of its middle, half a period behind
        ext, ext_m = _loads(law, w[layout.law])
        x = _cat(previous_angles, previous)
        acc = dyn.state_derivative(x, w[layout.held], law.nominal, ext, ext_m)[n : 2 * n]
        speeds = speeds + ((1.0 - 0.5 * beta) * s.period) * acc
    return _cat(angles, speeds), angles, speeds


def initial_state(law: DiscreteLaw, y, ref):
    """w_0 from the first measurement y_0 and reference r_0: the arm at rest (zero speeds
    for the difference), the law's own start (the improved law's bumpless observers, a
    zero integral), and the torque of the first sample already held (and waiting, with
    delay 1), so that the step at t_0 continues it without a jump."""
    layout = state_layout(law)
    n = 2 * law.n_joints
    y = np.asarray(y)
    angles = y[:n]
    speeds = 0.0 * angles if law.sampling.speed == "difference" else y[n : 2 * n]
    x = _cat(angles, speeds)
    z = _initial_law_state(law, x)
    tau = _limited(law, _law(law, x, ref, z)[0])
    parts = [
        angles if layout.angles.stop > layout.angles.start else np.zeros(0),
        speeds if layout.speeds.stop > layout.speeds.start else np.zeros(0),
        z,
        tau if law.sampling.delay_samples else np.zeros(0),
        tau,
    ]
    return _cat(*parts)


def discrete_step(law: DiscreteLaw, y, ref, w):
    """One sample of the drive: (u_k, w_k+1) from y_k, r_k and w_k (module docstring).

    Parameters
    ----------
    law : the law and its sampling; y : the measurement (`measurement_size` entries);
    ref : the reference (q_d and its derivatives 1 to 4); w : the controller state
        (`state_layout`). Any scalar type, batches, the tracer.

    Returns
    -------
    u : the torque to hold on [t_k, t_k+1) (N m); w_next : the state for t_k+1.
    """
    layout = state_layout(law)
    s = law.sampling
    w = np.asarray(w)
    x, angles, speeds = _sensed(law, y, w, layout)
    z = w[layout.law]
    own, zdot, integrates_torque = _law(law, x, ref, z)
    tau = _limited(law, own)
    u = w[layout.pending] if s.delay_samples else tau
    if integrates_torque.stop > integrates_torque.start:
        # the motor observer's rate is affine in the torque it integrates (coefficient 1):
        # from the law's own torque to the one held over [t_k, t_k+1)
        zdot = np.array(zdot)
        zdot[integrates_torque] = zdot[integrates_torque] + (u - own)
    z_next = z + s.period * zdot if len(z) else z
    pending = np.zeros(0)
    if s.delay_samples:
        pending = tau
        if s.predict:  # the torque for t_k+1, from the state and reference predicted there
            x_next = _predict(law, x, u, z_next)
            pending = _limited(law, _law(law, x_next, _advance_reference(ref, s.period), z_next)[0])
    return u, _cat(angles, speeds, z_next, pending, u)
