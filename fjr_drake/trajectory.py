"""Desired link trajectory (NOTES.md scenario): rest-to-rest, smooth to the 4th derivative.

    q_d(t) = q0 + (qf - q0) p(s),  s = clip(t / T, 0, 1),
    p(s) = 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9,

the 9th-order polynomial whose derivatives 1 to 4 vanish at both ends. It is
held as a Drake `PiecewisePolynomial` (one 9th-order segment, then a constant
hold), and fed to the diagram through a `TrajectorySource` that outputs q_d
and its derivatives 1 to 4: the backstepping law differentiates q_d four
times (Theorem 1, NOTES.md item 6).
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial

#: Coefficients of p(s) for s^0 .. s^9.
P9 = (0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0)

#: Number of derivatives of q_d the controllers need.
REFERENCE_DERIVATIVES = 4


@dataclass
class TrajectorySpec:
    """Rest-to-rest motion from `q0` to `qf` (rad) over `duration` (s), starting at `t0` (s)."""

    q0: list[float] = field(default_factory=lambda: [0.0, 0.0])
    qf: list[float] = field(default_factory=lambda: [math.pi, math.pi / 2])
    duration: float = 2.0
    t0: float = 0.0

    def __post_init__(self) -> None:
        for name in ("q0", "qf"):
            values = getattr(self, name)
            if len(values) != 2 or not all(math.isfinite(v) for v in values):
                raise ValueError(f"trajectory.{name} must be 2 finite angles, got {values!r}")
        if not (math.isfinite(self.duration) and self.duration > 0.0):
            raise ValueError(f"trajectory.duration must be > 0, got {self.duration!r}")
        if not (math.isfinite(self.t0) and self.t0 >= 0.0):
            raise ValueError(f"trajectory.t0 must be >= 0, got {self.t0!r}")


def make_trajectory(spec: TrajectorySpec, t_end: float) -> PiecewisePolynomial:
    """q_d as a PiecewisePolynomial on [0, max(t_end, motion end)]."""
    q0, qf = np.asarray(spec.q0, float), np.asarray(spec.qf, float)
    delta = qf - q0
    scale = [spec.duration**-k for k in range(len(P9))]
    segments, breaks = [], [0.0]
    if spec.t0 > 0.0:
        segments.append(_constant(q0))
        breaks.append(spec.t0)
    segments.append(
        np.array(
            [
                [
                    Polynomial(
                        [
                            q0[j] * (k == 0) + delta[j] * c * s
                            for k, (c, s) in enumerate(zip(P9, scale, strict=True))
                        ]
                    )
                ]
                for j in range(2)
            ]
        )
    )
    breaks.append(spec.t0 + spec.duration)
    segments.append(_constant(qf))
    breaks.append(max(t_end, breaks[-1]) + 1.0)
    return PiecewisePolynomial(segments, breaks)


def _constant(q):
    return np.array([[Polynomial([float(q[j])])] for j in range(2)])


def reference_at(spec: TrajectorySpec, t: float) -> np.ndarray:
    """(5, 2) array: q_d and its derivatives 1 to 4 at time t, in closed form (for tests)."""
    q0, qf = np.asarray(spec.q0, float), np.asarray(spec.qf, float)
    s = (t - spec.t0) / spec.duration
    out = np.zeros((REFERENCE_DERIVATIVES + 1, 2))
    if s <= 0.0:
        out[0] = q0
        return out
    if s >= 1.0:
        out[0] = qf
        return out
    poly = np.polynomial.Polynomial(P9)
    for k in range(REFERENCE_DERIVATIVES + 1):
        out[k] = (qf - q0) * poly.deriv(k)(s) / spec.duration**k if k else q0 + (qf - q0) * poly(s)
    return out
