"""Deployment realism: a sampled-data controller, torque limits and imperfect sensors.

`RealismSpec` (the scenario's `realism:` section) switches on, each on its own:

- a sampled-data controller: the controller's torque is sampled every
  `control_period` seconds and held (`SampleAndHold`, a Drake periodic
  discrete update, i.e. a zero-order hold);
- torque saturation per joint (`pydrake.systems.primitives.Saturation`);
- encoder quantisation of the four measured angles (`EncoderQuantizer`);
- seeded Gaussian noise on the measured angles and speeds (`SensorNoise`).

All are off by default, and then `sim.diagram.build_diagram` adds none of these
systems: the paper's runs are unchanged bit for bit. With them on, the
closed loop is (`sim.diagram.ApplyRealismConfig` wires it; the systems are in
`systems.realism`)

    plant.state -> (+ SensorNoise) -> EncoderQuantizer -> controller.state
    controller.tau -> SampleAndHold -> Saturation -> plant.tau (and the "tau" log)

Timing. At t_k = k T the hold latches the controller's output, computed
from the measurement y(t_k) and the reference r(t_k), and the plant receives
it on [t_k, t_k + T): zero computation delay. For the proposed controller,
which is static (direct feedthrough, no state), this is exactly the
discrete-time law tau_k = f(y_k, r_k). The baseline's integral of the
motor-angle error stays a continuous state driven by the (noisy, quantised)
measurement, i.e. an exact integrator rather than the forward-Euler sum of
a digital PID. The two differ by a phase of about w T / 2 at frequency w,
and the integral term matters only below its corner Ki / Kp = omega / 10 =
5.25 rad/s, 1.8 decades below the slowest rate studied (50 Hz = 314 rad/s):
0.05 rad there at 50 Hz, 0.013 rad at 200 Hz. Its proportional, derivative
and feedforward terms are sampled and held like the proposed law's
(tests/sim/test_realism_diagram.py runs both at 10 kHz against the continuous loop).

Noise. Sample k of the noise (one per control period, held in between: the
band-limited white noise a sampled sensor delivers) is row k of a table of
standard normal draws from `numpy.random.default_rng(seed)`, with the
scenario's `seed`, scaled by the standard deviations. It is a pure function
of (seed, k): a run repeated with the same seed is identical, and Drake's
`SetRandomContext` (which `RandomSimulation` calls in the sweeps) leaves it
unchanged.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from fjr_drake.model.dynamics import N_STATE

__all__ = [
    "ENCODER_COUNTS",
    "N_ANGLES",
    "RealismSpec",
    "noise_table",
    "quantize_angles",
    "sample_index",
]

#: Encoder of the realistic sensor set: 2^17 counts per revolution (17-bit absolute encoder).
ENCODER_COUNTS = 2**17
#: The four measured angles q1, q2, theta1, theta2 in the state (the package's order); the
#: speeds dq1 .. dtheta2 are the other four.
N_ANGLES = 4


@dataclass
class RealismSpec:
    """Actuator and sensor models, and the controller's sampling; all off by default."""

    # s; the controller's sample-and-hold period; 0: a continuous-time controller.
    control_period: float = 0.0
    # N m, per joint [joint 1, joint 2]; |tau_i| <= torque_limit[i]; []: unlimited
    # (.inf for one joint leaves that joint unlimited).
    torque_limit: list[float] = field(default_factory=list)
    # rad per count on q and theta (2 pi / counts per revolution); 0: exact angles.
    encoder_resolution: float = 0.0
    # rad, standard deviation of the Gaussian noise on each measured angle.
    angle_noise_std: float = 0.0
    # rad/s, standard deviation of the Gaussian noise on each measured speed.
    speed_noise_std: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_period) and self.control_period >= 0.0):
            raise ValueError(
                f"realism.control_period must be a finite period >= 0 s (0: continuous), "
                f"got {self.control_period!r}"
            )
        if len(self.torque_limit) not in (0, 2):
            raise ValueError(
                f"realism.torque_limit must be [] or one limit per joint (2 values), "
                f"got {self.torque_limit!r}"
            )
        for v in self.torque_limit:
            if not (v > 0.0):  # also rejects nan; .inf is allowed (no limit on that joint)
                raise ValueError(f"realism.torque_limit values must be > 0 N m, got {v!r}")
        for name in ("encoder_resolution", "angle_noise_std", "speed_noise_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"realism.{name} must be finite and >= 0 (0: off), got {v!r}")
        if self.sensors and self.control_period == 0.0:
            raise ValueError(
                "realism.encoder_resolution and the noise need realism.control_period > 0: "
                "the sensor models act on the samples a sampled-data controller takes"
            )

    @property
    def sampled(self) -> bool:
        return self.control_period > 0.0

    @property
    def limited(self) -> bool:
        return any(math.isfinite(v) for v in self.torque_limit)

    @property
    def noisy(self) -> bool:
        return self.angle_noise_std > 0.0 or self.speed_noise_std > 0.0

    @property
    def sensors(self) -> bool:
        return self.noisy or self.encoder_resolution > 0.0

    @property
    def enabled(self) -> bool:
        """Whether any model is on (off: the ideal continuous loop of the paper)."""
        return self.sampled or self.limited or self.sensors

    def noise_std(self) -> np.ndarray:
        """Per-state standard deviations: angles (rad) then speeds (rad/s)."""
        return np.repeat([self.angle_noise_std, self.speed_noise_std], N_ANGLES)

    @classmethod
    def realistic_sensors(cls, control_period: float, torque_limit=()) -> "RealismSpec":
        """The sensor set of the rate study (`fjr_drake.studies.rates`), an assumption of ours:
        a 2^17-count encoder on every angle (4.8e-5 rad), 1e-5 rad of angle noise
        (a fifth of a count: the encoder's interpolation jitter) and 1e-3 rad/s of
        speed noise (a filtered encoder difference), all 1 sigma."""
        return cls(
            control_period=control_period,
            torque_limit=list(torque_limit),
            encoder_resolution=2.0 * math.pi / ENCODER_COUNTS,
            angle_noise_std=1e-5,
            speed_noise_std=1e-3,
        )


# --------------------------------------------------------------------------- #
# Pure functions
# --------------------------------------------------------------------------- #


def quantize_angles(x, resolution: float) -> np.ndarray:
    """The state with its four angles rounded to the encoder's grid (speeds unchanged)."""
    y = np.array(x, dtype=float)
    if resolution > 0.0:
        y[:N_ANGLES] = np.round(y[:N_ANGLES] / resolution) * resolution
    return y


def noise_table(seed: int, n_samples: int, std) -> np.ndarray:
    """(n_samples, 8) Gaussian noise, row k the noise of control sample k; a function of
    `seed` only (numpy's PCG64), scaled by the per-state `std`."""
    rng = np.random.default_rng(int(seed))
    return rng.standard_normal((int(n_samples), N_STATE)) * np.asarray(std, float)


def sample_index(t: float, period: float) -> int:
    """k with t_k = k period <= t < t_{k+1}; a millionth of a period absorbs the
    rounding of the simulator's event times k * period."""
    return math.floor(t / period + 1e-6)
