"""The signals of a run: the desired link trajectory and the external disturbance.

The trajectory (docs/paper.md, the scenario) is rest-to-rest and smooth to the
4th derivative:

    q_d(t) = q0 + (qf - q0) p(s),  s = clip(t / T, 0, 1),
    p(s) = 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9,

the 9th-order polynomial whose derivatives 1 to 4 vanish at both ends. It is
held as a Drake `PiecewisePolynomial` (one 9th-order segment, then a constant
hold), and fed to the diagram through a `TrajectorySource` that outputs q_d
and its derivatives 1 to 4: the backstepping law differentiates q_d four
times (Theorem 1, docs/paper.md R6).

The disturbance is a rectangular torque pulse (or a step) on the chosen joints,
a zero-order-hold `PiecewisePolynomial` fed through a `TrajectorySource` into
the plant's "disturbance" port (link side, the tau_ext of (13)). A pulse lasts
`duration` seconds from `start`; a step never ends.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial

from fjr_drake.laws.reference import REFERENCE_DERIVATIVES

__all__ = [
    "P9",
    "REFERENCE_DERIVATIVES",
    "SHAPES",
    "SIDES",
    "DisturbanceSpec",
    "TrajectorySpec",
    "make_disturbance",
    "make_trajectory",
    "reference_at",
]

#: Coefficients of p(s) for s^0 .. s^9.
P9 = (0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0)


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


SHAPES = ("pulse", "step", "none")
SIDES = ("link",)


@dataclass
class DisturbanceSpec:
    """A rectangular torque pulse (or step) on the link side of the chosen joints."""

    amplitude: float = 100.0  # N m
    start: float = 2.3  # s
    duration: float = 0.01  # s (pulse only)
    shape: str = "pulse"  # "pulse", "step" or "none"
    joints: list[int] = field(default_factory=lambda: [0, 1])  # 0-based joint indices
    side: str = "link"  # the external torque of (13); the motor side is not modelled

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"disturbance.shape must be one of {SHAPES}, got {self.shape!r}")
        if self.side not in SIDES:
            raise ValueError(f"disturbance.side must be one of {SIDES}, got {self.side!r}")
        if not math.isfinite(self.amplitude):
            raise ValueError(f"disturbance.amplitude must be finite, got {self.amplitude!r}")
        if not (math.isfinite(self.start) and self.start >= 0.0):
            raise ValueError(f"disturbance.start must be >= 0, got {self.start!r}")
        if self.shape == "pulse" and not (math.isfinite(self.duration) and self.duration > 0.0):
            raise ValueError(f"disturbance.duration must be > 0, got {self.duration!r}")
        if not self.joints or any(j not in (0, 1) for j in self.joints):
            raise ValueError(f"disturbance.joints must be a subset of [0, 1], got {self.joints!r}")

    def vector(self) -> np.ndarray:
        """The torque vector while the disturbance is on."""
        tau = np.zeros(2)
        if self.shape != "none":
            tau[list(self.joints)] = self.amplitude
        return tau

    def edges(self, t_end: float) -> list[float]:
        """The times in (0, t_end) where the torque jumps (a simulation should stop there)."""
        if self.shape == "none":
            return []
        times = [self.start, self.start + self.duration] if self.shape == "pulse" else [self.start]
        return [t for t in times if 0.0 < t < t_end]

    def value_at(self, t: float) -> np.ndarray:
        """The disturbance torque at time t (closed form, for analysis and tests)."""
        on = t >= self.start and (self.shape == "step" or t < self.start + self.duration)
        return self.vector() if on else np.zeros(2)


def make_disturbance(spec: DisturbanceSpec, t_end: float) -> PiecewisePolynomial:
    """The disturbance as a zero-order hold on [0, t_end + 1]."""
    horizon = max(t_end, spec.start + spec.duration) + 1.0
    on = spec.vector()[:, None]
    off = np.zeros((2, 1))
    if spec.shape == "none":
        return PiecewisePolynomial.ZeroOrderHold([0.0, horizon], np.hstack([off, off]))
    breaks, values = [0.0], [off]
    if spec.start > 0.0:
        breaks.append(spec.start)
        values.append(on)
    else:
        values[0] = on
    if spec.shape == "pulse":
        breaks.append(spec.start + spec.duration)
        values.append(off)
    breaks.append(horizon)
    values.append(values[-1])
    return PiecewisePolynomial.ZeroOrderHold(breaks, np.hstack(values))
