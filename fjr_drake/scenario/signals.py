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

The disturbance is a rectangular torque pulse (or a step, or a sinusoid) on the
chosen joints, a zero-order-hold `PiecewisePolynomial` fed through a
`TrajectorySource` into the plant: its "disturbance" port (`side: link`, the
paper's, the tau_ext of (13)), its "motor_disturbance" port (`side: motor`, the
tau_m of (14): J ddtheta + B dtheta + K (theta - q) = tau + tau_m), or both (`side:
both`, the same torque on each side). A pulse lasts `duration` seconds from
`start`; a step never ends.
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
            if not values or not all(math.isfinite(v) for v in values):
                raise ValueError(
                    f"trajectory.{name} must be finite angles, one per joint, got {values!r}"
                )
        if len(self.q0) != len(self.qf):
            raise ValueError(
                f"trajectory.q0 has {len(self.q0)} angles and trajectory.qf {len(self.qf)}: "
                "give one per joint in both"
            )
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
                for j in range(q0.size)
            ]
        )
    )
    breaks.append(spec.t0 + spec.duration)
    segments.append(_constant(qf))
    breaks.append(max(t_end, breaks[-1]) + 1.0)
    return PiecewisePolynomial(segments, breaks)


def _constant(q):
    return np.array([[Polynomial([float(q[j])])] for j in range(len(q))])


def reference_at(spec: TrajectorySpec, t: float) -> np.ndarray:
    """(5, n) array: q_d and its derivatives 1 to 4 at time t, in closed form (for tests)."""
    q0, qf = np.asarray(spec.q0, float), np.asarray(spec.qf, float)
    s = (t - spec.t0) / spec.duration
    out = np.zeros((REFERENCE_DERIVATIVES + 1, q0.size))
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


SHAPES = ("pulse", "step", "sine", "none")
#: Knots per period of the sine's cubic Hermite interpolant: its error is about
#: (2 pi / 64)^4 / 384 = 2.4e-7 of the amplitude.
SINE_KNOTS_PER_PERIOD = 64
#: Where the torque acts: "link" (tau_ext of (13), the paper's), "motor" (tau_m of (14))
#: or "both" (the same torque on both sides).
SIDES = ("link", "motor", "both")


@dataclass
class DisturbanceSpec:
    """A torque pulse, step or sinusoid on the chosen joints, on the link side, the motor
    side or both (`side`).

    pulse: amplitude on [start, start + duration); step: amplitude from start on;
    sine: amplitude * weight_j * sin(2 pi frequency (t - start) + phase_j) on
    [start, start + duration); none: zero."""

    amplitude: float = 100.0  # N m
    start: float = 2.3  # s
    duration: float = 0.01  # s (pulse and sine)
    shape: str = "pulse"  # one of SHAPES
    joints: list[int] = field(default_factory=lambda: [0, 1])  # 0-based joint indices
    side: str = "link"  # one of SIDES: tau_ext of (13), tau_m of (14), or both
    frequency: float = 0.0  # Hz (sine only)
    # Per joint (2 values, or [] for 1 on each of `joints`): amplitude factors, and the
    # sine's phases in rad ([] for 0). Used to aim a sinusoid at a direction of inputs.
    weights: list[float] = field(default_factory=list)
    phases: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"disturbance.shape must be one of {SHAPES}, got {self.shape!r}")
        if self.side not in SIDES:
            raise ValueError(f"disturbance.side must be one of {SIDES}, got {self.side!r}")
        if not math.isfinite(self.amplitude):
            raise ValueError(f"disturbance.amplitude must be finite, got {self.amplitude!r}")
        if not (math.isfinite(self.start) and self.start >= 0.0):
            raise ValueError(f"disturbance.start must be >= 0, got {self.start!r}")
        windowed = self.shape in ("pulse", "sine")
        if windowed and not (math.isfinite(self.duration) and self.duration > 0.0):
            raise ValueError(f"disturbance.duration must be > 0, got {self.duration!r}")
        if not self.joints or any(
            isinstance(j, bool) or not isinstance(j, int) or j < 0 for j in self.joints
        ):
            raise ValueError(
                f"disturbance.joints must be 0-based joint indices (e.g. [0, 1]), got "
                f"{self.joints!r}"
            )
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"disturbance.joints lists a joint twice: {self.joints!r}")
        if self.shape == "sine" and not (math.isfinite(self.frequency) and self.frequency > 0.0):
            raise ValueError(f"disturbance.frequency must be > 0 Hz, got {self.frequency!r}")
        for name in ("weights", "phases"):
            values = list(getattr(self, name))
            if not all(math.isfinite(v) for v in values):
                raise ValueError(
                    f"disturbance.{name} must be [] or finite numbers, one per joint, "
                    f"got {values!r}"
                )
        if self.weights and self.phases and len(self.weights) != len(self.phases):
            raise ValueError("disturbance.weights and phases must have one entry per joint each")

    def check_joints(self, n: int) -> None:
        """Raise ValueError unless the joints, weights and phases fit an arm of n joints."""
        bad = [j for j in self.joints if not 0 <= j < n]
        if bad:
            raise ValueError(
                f"disturbance.joints {self.joints!r}: the arm has {n} joints (0-based indices "
                f"0 to {n - 1})"
            )
        for name in ("weights", "phases"):
            values = getattr(self, name)
            if values and len(values) != n:
                raise ValueError(
                    f"disturbance.{name} has {len(values)} entries: give one per joint ({n}) or []"
                )

    @property
    def on_link(self) -> bool:
        """Whether the torque acts on the link side (tau_ext of (13))."""
        return self.side in ("link", "both")

    @property
    def on_motor(self) -> bool:
        """Whether the torque acts on the motor side (tau_m of (14))."""
        return self.side in ("motor", "both")

    def sides(self, torque) -> np.ndarray:
        """[tau_ext, tau_m] (2n, ...) of a torque (n, ...): the loop layouts' external
        torques, each side the torque or zero."""
        torque = np.asarray(torque, float)
        return np.concatenate([float(self.on_link) * torque, float(self.on_motor) * torque])

    def vector(self, n: int = 2) -> np.ndarray:
        """The torque vector (n joints) while the disturbance is on (a sine's amplitudes)."""
        self.check_joints(n)
        tau = np.zeros(n)
        if self.shape != "none":
            tau[list(self.joints)] = self.amplitude
            if self.weights:
                tau = tau * np.asarray(self.weights, float)
        return tau

    def _phases(self, n: int = 2) -> np.ndarray:
        return np.asarray(self.phases, float) if self.phases else np.zeros(n)

    def edges(self, t_end: float) -> list[float]:
        """The times in (0, t_end) where the torque jumps (a simulation should stop there)."""
        if self.shape == "none":
            return []
        end = self.start + self.duration
        times = [self.start, end] if self.shape in ("pulse", "sine") else [self.start]
        return [t for t in times if 0.0 < t < t_end]

    def value_at(self, t: float, n: int = 2) -> np.ndarray:
        """The disturbance torque (n joints) at time t (closed form, for analysis and tests)."""
        on = t >= self.start and (self.shape == "step" or t < self.start + self.duration)
        if not on or self.shape == "none":
            return np.zeros(n)
        if self.shape == "sine":
            angle = 2 * math.pi * self.frequency * (t - self.start) + self._phases(n)
            return self.vector(n) * np.sin(angle)
        return self.vector(n)


def _sine(spec: DisturbanceSpec, t0: float, t1: float, joints: int) -> PiecewisePolynomial:
    """The sinusoid on [t0, t1] as a cubic Hermite spline with its exact derivative."""
    n = max(2, math.ceil((t1 - t0) * spec.frequency * SINE_KNOTS_PER_PERIOD)) + 1
    times = np.linspace(t0, t1, n)
    w = 2 * math.pi * spec.frequency
    angle = w * (times - spec.start)[None, :] + spec._phases(joints)[:, None]
    amplitude = spec.vector(joints)[:, None]
    return PiecewisePolynomial.CubicHermite(
        times, amplitude * np.sin(angle), amplitude * w * np.cos(angle)
    )


def make_disturbance(spec: DisturbanceSpec, t_end: float, n: int = 2) -> PiecewisePolynomial:
    """The disturbance (n joints) on [0, t_end + 1]: a zero-order hold (pulse, step), or zero
    and a cubic Hermite spline of the sinusoid (sine)."""
    horizon = max(t_end, spec.start + spec.duration) + 1.0
    if spec.shape == "sine":
        end = min(spec.start + spec.duration, horizon - 0.5)
        off = np.zeros((n, 2))
        pieces = []
        if spec.start > 0.0:
            pieces.append(PiecewisePolynomial.ZeroOrderHold([0.0, spec.start], off))
        pieces.append(_sine(spec, spec.start, end, n))
        pieces.append(PiecewisePolynomial.ZeroOrderHold([end, horizon], off))
        trajectory = pieces[0]
        for piece in pieces[1:]:
            trajectory.ConcatenateInTime(piece)
        return trajectory
    on = spec.vector(n)[:, None]
    off = np.zeros((n, 1))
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
