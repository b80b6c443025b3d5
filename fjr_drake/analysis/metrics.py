"""Scalar metrics of a logged closed-loop run (docs/paper.md, "Metrics").

Every function here is a pure function of numpy arrays taken from a log: sample
times ``t`` of shape ``(N,)`` and per-joint signals of shape ``(n_joints, N)``
(``n_joints = 2`` for the arm), i.e. link angles ``q``, desired angles
``q_desired`` and motor torques ``tau``. Nothing here simulates or touches Drake.

The functions implement the metric table of docs/paper.md:

==========================  ==================================================
``e(t)``                    ``q(t) - q_d(t)`` per joint, in rad
``rms_error``               RMS of ``e`` over all samples and joints, ``[0, t_end]``
``max_error_motion``        ``max |e|`` on ``[0, t_dist)``
``peak_error_disturbance``  ``max |e|`` on ``[t_dist, t_end]``
``final_error``             ``max_j |e_j(t_end)|``
``recovery_time``           time after ``t_dist`` after which
                            ``max_j |e_j(t) - e_j(t_end)|`` stays ``<= tol``
``oscillations``            summed over joints, sign changes of
                            ``e_j(t) - e_j(t_end)`` on ``[t_dist, t_end]``,
                            counting only excursions beyond ``tol``
``peak_torque``             ``max |tau|``
``torque_variation``        ``sum |delta tau| / duration`` (chattering measure)
==========================  ==================================================

Beyond the table, two measures of a torque that rides its limit or chatters, which every
run's targets read (`analysis.targets`): ``saturated_fraction`` (the fraction of the
samples at which some joint's torque is at its limit, ``|tau_j| >= (1 - 1e-9)
limit_j``; 0 without a limit) and ``torque_variation_ratio`` (``torque_variation``
against the nominal run's: the same controller on the nominal plant, continuous and
ideal, whose torque moves only as much as the motion and the disturbance need;
`analysis.evaluate.reference_scenario`). A bang-bang loop at its limit can meet every
tracking target; these two see it.

Beyond the table, for the load-rejection targets of the improved law (issue 12):
``settle_time`` (the time after ``t_dist`` from which ``max_j |e_j(t)| <= tol``
for good: the *absolute* error, so a steady offset never settles) and
``error_integral`` (``int e_j dt`` over ``[t_dist, t_end]`` per joint).

with the paper's scenario values as defaults: the disturbance starts at
``t_dist = 2.3`` s and ``tol = 1e-3`` rad. Both are keyword arguments, since a
scenario may move the disturbance. They are the numbers behind the paper's
claims that the proposed controller "shows no oscillation" (``oscillations``)
and "converges quickly after the disturbance" (``recovery_time``,
``peak_error_disturbance``), and that it does so without chattering
(``torque_variation``).

Conventions, chosen here where that table leaves room:

- Windows are sets of samples. The motion window is ``0 <= t < t_dist``, the
  disturbance window ``t_dist <= t <= t_end``; so the sample at exactly
  ``t = t_dist`` belongs to the disturbance window. To keep that boundary
  robust to floating-point round-off in logged times (``k * dt``), a sample
  within ``TIME_TOL`` (1e-9 s, far below any log spacing) of ``t_dist`` counts
  as being at ``t_dist``.
- ``rms_error`` is the mean over samples, which is the time average because the
  log is uniform; uniformity is not checked.
- A window with no sample raises ``ValueError`` naming the window (e.g.
  ``t_dist`` after ``t_end`` for the disturbance metrics): an empty window is a
  mistake in the scenario or the call, not a result.
- Bad input raises ``ValueError``: non-2-D signals, signals whose number of
  samples differs from ``len(t)``, ``q`` and ``q_desired`` of different shapes,
  fewer than 2 samples, non-finite or non-increasing ``t``, non-finite
  ``t_dist``, negative or non-finite ``tol``.
- Non-finite data (NaN or inf in ``q``, ``q_desired``, ``tau``) is *not* bad
  input: a diverged run must still be recordable. A metric returns ``nan`` if
  any sample it reads is non-finite (``oscillations`` then returns the float
  ``nan`` instead of an int), and no numpy warning is emitted.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "CHATTER_METRICS",
    "DEFAULT_TOL",
    "DEFAULT_T_DIST",
    "METRIC_NAMES",
    "compute_metrics",
    "error_integral",
    "final_error",
    "max_error_motion",
    "oscillations",
    "peak_error_disturbance",
    "peak_torque",
    "recovery_time",
    "rms_error",
    "saturated_fraction",
    "settle_time",
    "torque_split",
    "torque_variation",
    "torque_variation_ratio",
    "tracking_error",
]

#: Keys of the dict returned by `compute_metrics`, in this order.
METRIC_NAMES = (
    "rms_error",
    "max_error_motion",
    "peak_error_disturbance",
    "final_error",
    "recovery_time",
    "oscillations",
    "peak_torque",
    "torque_variation",
)

#: The measures of a torque at its limit or chattering (`saturated_fraction`,
#: `torque_variation_ratio`), beside the table's.
CHATTER_METRICS = ("saturated_fraction", "torque_variation_ratio")
#: Relative margin under which a torque counts as at its limit (the saturation's output
#: equals the limit to round-off).
LIMIT_TOL = 1e-9

#: Paper scenario: the disturbance pulse starts at 2.3 s.
DEFAULT_T_DIST = 2.3  # s
#: Threshold of `recovery_time` and `oscillations` (docs/paper.md).
DEFAULT_TOL = 1e-3  # rad
#: A sample this close to a window boundary counts as being on it (s).
TIME_TOL = 1e-9


# --------------------------------------------------------------------------- #
# Input checks
# --------------------------------------------------------------------------- #


def _as_times(t: ArrayLike) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t must be 1-D of shape (N,), got shape {t.shape}")
    if t.size < 2:
        raise ValueError(f"need at least 2 samples, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t must be finite")
    if not np.all(np.diff(t) > 0.0):
        raise ValueError("t must be strictly increasing")
    return t


def _as_signal(x: ArrayLike, name: str, n_samples: int | None = None) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"{name} must be 2-D of shape (n_joints, N), got shape {x.shape}")
    if n_samples is None:
        if x.shape[1] < 2:
            raise ValueError(f"need at least 2 samples, got {x.shape[1]} in {name}")
    elif x.shape[1] != n_samples:
        raise ValueError(f"{name} has {x.shape[1]} samples (shape {x.shape}) but t has {n_samples}")
    return x


def _check_t_dist(t_dist: float) -> float:
    t_dist = float(t_dist)
    if not math.isfinite(t_dist):
        raise ValueError(f"t_dist must be finite, got {t_dist}")
    return t_dist


def _check_tol(tol: float) -> float:
    tol = float(tol)
    if not (math.isfinite(tol) and tol >= 0.0):
        raise ValueError(f"tol must be finite and >= 0, got {tol}")
    return tol


def _motion_mask(t: np.ndarray, t_dist: float) -> np.ndarray:
    """Samples of [0, t_dist); nonempty, else ValueError."""
    mask = (t >= -TIME_TOL) & (t < t_dist - TIME_TOL)
    if not mask.any():
        raise ValueError(
            f"motion window [0, t_dist) = [0, {t_dist}) holds no sample "
            f"(log covers [{t[0]}, {t[-1]}])"
        )
    return mask


def _disturbance_start(t: np.ndarray, t_dist: float) -> int:
    """Index of the first sample of [t_dist, t_end]; ValueError if there is none."""
    k = int(np.searchsorted(t, t_dist - TIME_TOL, side="left"))
    if k >= t.size:
        raise ValueError(
            f"disturbance window [t_dist, t_end] = [{t_dist}, {t[-1]}] holds no sample"
        )
    return k


def _max_abs(x: np.ndarray) -> float:
    """max |x|, nan if any element is non-finite."""
    if not np.all(np.isfinite(x)):
        return math.nan
    return float(np.max(np.abs(x)))


# --------------------------------------------------------------------------- #
# Metrics
# --------------------------------------------------------------------------- #


def tracking_error(q: ArrayLike, q_desired: ArrayLike) -> np.ndarray:
    """Tracking error ``e = q - q_desired``, shape ``(n_joints, N)``, in rad.

    Non-finite inputs give non-finite entries (``inf - inf`` gives ``nan``)
    without a warning.
    """
    q = _as_signal(q, "q")
    q_desired = _as_signal(q_desired, "q_desired")
    if q.shape != q_desired.shape:
        raise ValueError(f"q has shape {q.shape} but q_desired has shape {q_desired.shape}")
    with np.errstate(invalid="ignore", over="ignore"):
        return q - q_desired


def rms_error(t: ArrayLike, e: ArrayLike) -> float:
    """Root mean square of ``e`` over all samples of ``[0, t_end]`` and all joints (rad)."""
    t = _as_times(t)
    e = _as_signal(e, "e", t.size)
    mask = t >= -TIME_TOL
    if not mask.any():
        raise ValueError(f"window [0, t_end] holds no sample (log covers [{t[0]}, {t[-1]}])")
    x = e[:, mask]
    if not np.all(np.isfinite(x)):
        return math.nan
    # Scale by the peak so that squaring a huge (diverging but finite) error
    # cannot overflow.
    peak = float(np.max(np.abs(x)))
    if peak == 0.0:
        return 0.0
    return peak * float(np.sqrt(np.mean((x / peak) ** 2)))


def max_error_motion(t: ArrayLike, e: ArrayLike, t_dist: float = DEFAULT_T_DIST) -> float:
    """``max |e|`` over joints and the samples of the motion window ``[0, t_dist)`` (rad).

    The sample at ``t = t_dist`` is *not* in this window. Raises ``ValueError``
    if the window holds no sample.
    """
    t = _as_times(t)
    e = _as_signal(e, "e", t.size)
    t_dist = _check_t_dist(t_dist)
    return _max_abs(e[:, _motion_mask(t, t_dist)])


def peak_error_disturbance(t: ArrayLike, e: ArrayLike, t_dist: float = DEFAULT_T_DIST) -> float:
    """``max |e|`` over joints and the samples of ``[t_dist, t_end]`` (rad).

    The sample at ``t = t_dist`` is in this window. Raises ``ValueError`` if the
    window holds no sample (``t_dist > t_end``).
    """
    t = _as_times(t)
    e = _as_signal(e, "e", t.size)
    t_dist = _check_t_dist(t_dist)
    return _max_abs(e[:, _disturbance_start(t, t_dist) :])


def final_error(e: ArrayLike) -> float:
    """``max_j |e_j(t_end)|``: the largest joint error at the last sample (rad)."""
    e = _as_signal(e, "e")
    return _max_abs(e[:, -1])


def _after_disturbance(t, e, t_dist):
    """(t, the samples of e on [t_dist, t_end] or None if any is non-finite, the index of
    the first), after checking the inputs."""
    t = _as_times(t)
    e = _as_signal(e, "e", t.size)
    k0 = _disturbance_start(t, _check_t_dist(t_dist))
    window = e[:, k0:]
    return t, (window if np.all(np.isfinite(window)) else None), k0


def recovery_time(
    t: ArrayLike,
    e: ArrayLike,
    t_dist: float = DEFAULT_T_DIST,
    tol: float = DEFAULT_TOL,
) -> float:
    """Time the error needs to settle after the disturbance, in s, measured from ``t_dist``.

    With ``dev(t) = max_j |e_j(t) - e_j(t_end)|``, let ``t_recover`` be the
    earliest sample time ``>= t_dist`` such that ``dev <= tol`` at that sample
    and at every later one. The result is the duration ``t_recover - t_dist``,
    so 0.0 if ``dev`` already stays within ``tol`` from ``t_dist`` on (and at
    most ``t_end - t_dist``, since ``dev(t_end) = 0``). It is measured relative
    to the final error, so a constant offset does not count as "not recovered";
    `final_error` reports that offset.

    If ``t_dist`` falls between samples, ``t_recover`` can be the first sample
    after it, and the result is then that sample's distance from ``t_dist``.
    Raises ``ValueError`` if ``[t_dist, t_end]`` holds no sample. Returns
    ``nan`` if ``e`` is non-finite anywhere in the window.
    """
    t, window, k0 = _after_disturbance(t, e, t_dist)
    tol = _check_tol(tol)
    if window is None:
        return math.nan
    dev = np.max(np.abs(window - window[:, -1:]), axis=0)
    outside = np.flatnonzero(dev > tol)
    k = k0 if outside.size == 0 else k0 + int(outside[-1]) + 1
    # dev(t_end) == 0 <= tol, so k is a valid index.
    duration = float(t[k] - t_dist)
    return 0.0 if duration <= TIME_TOL else duration


def oscillations(
    t: ArrayLike,
    e: ArrayLike,
    t_dist: float = DEFAULT_T_DIST,
    tol: float = DEFAULT_TOL,
) -> int | float:
    """Number of sign changes of the error about its final value after ``t_dist``.

    For each joint ``j``, take ``d = e_j - e_j(t_end)`` on the samples of
    ``[t_dist, t_end]``, keep only the samples with ``|d| > tol``, and count
    the changes of sign between consecutive kept samples. The result is the
    sum over joints. Wiggles within ``±tol`` thus never count, and neither
    does an excursion that leaves the band and comes back on the same side;
    one that crosses from above ``+tol`` to below ``-tol`` counts once, however
    long it lingers inside the band in between.

    Returns an int; ``nan`` (a float) if ``e`` is non-finite anywhere in the
    window. Raises ``ValueError`` if ``[t_dist, t_end]`` holds no sample.
    """
    t, window, _ = _after_disturbance(t, e, t_dist)
    tol = _check_tol(tol)
    if window is None:
        return math.nan
    count = 0
    for e_j in window:
        d = e_j - e_j[-1]
        signs = np.sign(d[np.abs(d) > tol])
        count += int(np.count_nonzero(signs[1:] != signs[:-1]))
    return count


def settle_time(
    t: ArrayLike,
    e: ArrayLike,
    t_dist: float = DEFAULT_T_DIST,
    tol: float = DEFAULT_TOL,
) -> float:
    """Time from ``t_dist`` until ``max_j |e_j|`` stays ``<= tol`` for good, in s.

    Unlike `recovery_time` it measures the error itself, not its deviation from the
    final value: a run that keeps an offset larger than ``tol`` never settles. 0.0 if
    the error is within ``tol`` from ``t_dist`` on; ``nan`` if it is outside at the
    last sample (or non-finite in the window). Raises ``ValueError`` if
    ``[t_dist, t_end]`` holds no sample.
    """
    t, window, k0 = _after_disturbance(t, e, t_dist)
    tol = _check_tol(tol)
    if window is None:
        return math.nan
    outside = np.flatnonzero(np.max(np.abs(window), axis=0) > tol)
    if outside.size == 0:
        return 0.0
    k = k0 + int(outside[-1]) + 1
    if k >= t.size:
        return math.nan
    duration = float(t[k] - t_dist)
    return 0.0 if duration <= TIME_TOL else duration


def error_integral(t: ArrayLike, e: ArrayLike, t_dist: float = DEFAULT_T_DIST) -> np.ndarray:
    """``int_{t_dist}^{t_end} e_j dt`` per joint (rad s), left Riemann sums on the log.

    Zero after a pulse for any linear loop that removes a constant load with zero
    steady error (docs/improved.md): the measure of a kick-back."""
    t = _as_times(t)
    e = _as_signal(e, "e", t.size)
    k0 = _disturbance_start(t, _check_t_dist(t_dist))
    window, dt = e[:, k0:], np.diff(t[k0:])
    return np.sum(window[:, :-1] * dt, axis=1)


def peak_torque(tau: ArrayLike) -> float:
    """``max |tau|`` over all samples and joints (N m)."""
    tau = _as_signal(tau, "tau")
    return _max_abs(tau)


def torque_variation(t: ArrayLike, tau: ArrayLike) -> float:
    """Chattering measure ``sum |delta tau| / duration``, in N m / s.

    The sum runs over all pairs of consecutive samples and over all joints
    (the total variation of ``tau``), and ``duration = t_end - t_0`` is the
    span of the log. For a torque that moves monotonically this is
    ``|tau(t_end) - tau(t_0)|`` summed over joints, divided by the duration;
    chattering makes it large. Returns ``nan`` if ``tau`` has a non-finite
    sample.
    """
    t = _as_times(t)
    tau = _as_signal(tau, "tau", t.size)
    if not np.all(np.isfinite(tau)):
        return math.nan
    with np.errstate(over="ignore"):  # finite but huge torques give inf, not a warning
        total = float(np.sum(np.abs(np.diff(tau, axis=1))))
    return total / float(t[-1] - t[0])


def saturated_fraction(tau: ArrayLike, limit) -> float:
    """Fraction of the samples at which some joint's torque is at its limit,
    ``|tau_j| >= (1 - LIMIT_TOL) limit_j`` (``limit`` per joint; ``inf``: unlimited).

    0.0 when no joint has a finite limit; ``nan`` if ``tau`` has a non-finite sample."""
    tau = _as_signal(tau, "tau")
    limit = np.broadcast_to(np.asarray(limit, dtype=float), (tau.shape[0],))
    if np.any(np.isnan(limit)) or np.any(limit <= 0.0):
        raise ValueError(f"limit must be > 0 per joint (inf: unlimited), got {limit}")
    if not np.all(np.isfinite(tau)):
        return math.nan
    finite = np.isfinite(limit)
    if not finite.any():
        return 0.0
    at = np.abs(tau[finite]) >= (1.0 - LIMIT_TOL) * limit[finite, None]
    return float(np.mean(np.any(at, axis=0)))


def torque_variation_ratio(variation: float, reference: float) -> float:
    """``torque_variation`` of a run against the nominal run's (module docstring); ``nan``
    if either is not finite or the reference is not positive."""
    variation, reference = float(variation), float(reference)
    if not (math.isfinite(variation) and math.isfinite(reference) and reference > 0.0):
        return math.nan
    return variation / reference


def torque_split(x: ArrayLike, tau: ArrayLike, stiffness, damping, tau_motor=None) -> dict:
    """Where the peak torque goes: at the sample and joint of ``max |tau|``, the motor
    equation (14) ``tau + tau_m = J ddtheta + B dtheta + K (theta - q)`` split into its
    terms, read off the logged state ``x = [q, theta, dq, dtheta]`` (shape ``(4 n, N)``).

    Returns ``{"sample", "joint" (0-based), "torque", "motor_inertia" (J ddtheta, N m: the
    rest of the equation, exact without a model of J), "spring" (K (theta - q)),
    "damping" (B dtheta)}``; ``stiffness``, ``damping`` per joint, ``tau_motor`` the
    motor-side disturbance's log (``(n, N)``; None: none). ``nan`` entries for a run with
    a non-finite sample."""
    tau = _as_signal(tau, "tau")
    x = _as_signal(x, "x", tau.shape[1])
    n = tau.shape[0]
    if x.shape[0] != 4 * n:
        raise ValueError(f"x must have 4 n = {4 * n} rows for {n} torques, got {x.shape[0]}")
    if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(x))):
        nan = math.nan
        return {"sample": -1, "joint": -1, "torque": nan, "motor_inertia": nan,
                "spring": nan, "damping": nan}  # fmt: skip
    joint, sample = np.unravel_index(int(np.argmax(np.abs(tau))), tau.shape)
    q, theta, dtheta = x[joint, sample], x[n + joint, sample], x[3 * n + joint, sample]
    spring = float(np.asarray(stiffness, dtype=float)[joint] * (theta - q))
    damp = float(np.asarray(damping, dtype=float)[joint] * dtheta)
    torque = float(tau[joint, sample])
    extra = 0.0 if tau_motor is None else float(np.asarray(tau_motor)[joint, sample])
    return {"sample": int(sample), "joint": int(joint), "torque": torque,
            "motor_inertia": torque + extra - spring - damp, "spring": spring,
            "damping": damp}  # fmt: skip


def compute_metrics(
    t: ArrayLike,
    q: ArrayLike,
    q_desired: ArrayLike,
    tau: ArrayLike,
    t_dist: float = DEFAULT_T_DIST,
    tol: float = DEFAULT_TOL,
) -> dict[str, float]:
    """All metrics of the table for one logged run, keyed by `METRIC_NAMES`.

    ``oscillations`` is an int (``nan`` if the error is non-finite). Raises
    ``ValueError`` for bad input or an empty window, as the single metrics do.
    """
    t = _as_times(t)
    q = _as_signal(q, "q", t.size)
    q_desired = _as_signal(q_desired, "q_desired", t.size)
    tau = _as_signal(tau, "tau", t.size)
    e = tracking_error(q, q_desired)
    metrics = {
        "rms_error": rms_error(t, e),
        "max_error_motion": max_error_motion(t, e, t_dist=t_dist),
        "peak_error_disturbance": peak_error_disturbance(t, e, t_dist=t_dist),
        "final_error": final_error(e),
        "recovery_time": recovery_time(t, e, t_dist=t_dist, tol=tol),
        "oscillations": oscillations(t, e, t_dist=t_dist, tol=tol),
        "peak_torque": peak_torque(tau),
        "torque_variation": torque_variation(t, tau),
    }
    assert tuple(metrics) == METRIC_NAMES
    return metrics
