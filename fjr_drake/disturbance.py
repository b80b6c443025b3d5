"""External link-side disturbance torque (NOTES.md scenario: 100 N m pulse on both joints).

The disturbance is a zero-order-hold `PiecewisePolynomial` fed through a
`TrajectorySource` into the plant's "disturbance" port. A pulse lasts
`duration` seconds from `start`; a step never ends.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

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
