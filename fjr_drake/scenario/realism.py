"""Deployment realism: a sampled-data controller, torque limits and imperfect sensors.

`RealismSpec` (the scenario's `realism:` section) switches on, each on its own:

- a discrete-time controller (`control_period` T > 0): the law runs as the drive runs
  it (`laws.discrete`, the Drake wrapper `systems.controllers.DiscreteController`): at
  t_k = k T it reads the measurement y(t_k) and the reference r(t_k), updates every
  state it has (speed estimate, observers, integral) by a stated discretisation, and
  holds its torque until the next sample; nothing inside it integrates between samples;
- where its speeds come from (`speed`): "sensor" (measured speeds, with their noise) or
  "difference" (the backward difference of the quantised angles, through a first-order
  filter of cutoff `speed_filter`);
- a computation delay (`delay_samples`): 0, the torque from y(t_k) is applied from t_k;
  1, from t_k+1;
- torque saturation per joint: the drive clips its own output (so its observer knows the
  torque the motor receives), and the actuator (`pydrake.systems.primitives.Saturation`)
  clips what reaches the plant (the same torque, for a sampled controller; for a
  continuous one, the only clip);
- encoder quantisation of the four measured angles (`EncoderQuantizer`);
- seeded Gaussian noise on the measured angles and speeds (`SensorNoise`).

All are off by default, and then `sim.diagram.build_diagram` adds none of these
systems: the paper's runs are unchanged bit for bit. With them on, the
closed loop is (`sim.diagram.ApplySensorConfig`, `ApplyActuatorConfig`; the systems are
in `systems.realism`)

    plant.state -> (+ SensorNoise) -> EncoderQuantizer -> controller.state
    controller.tau (held) -> Saturation -> plant.tau (and the "tau" log)

Timing. The encoder and the noise are read by the controller only at its samples: its
periodic update at t_k evaluates the measured port once, with the plant's state at t_k
(a drive latches its encoder counts at the sample instant and differences them). The
held torque changes exactly at the samples. A continuous-time controller with a torque
limit (control_period 0) keeps the continuous law, with the saturation after it.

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

from fjr_drake.design.period import MIN_DESIGN_PERIOD
from fjr_drake.laws.discrete import DELAYS, SPEED_SOURCES, Sampling

__all__ = [
    "DRIVE_SPEED_FILTER_RATIO",
    "ENCODER_COUNTS",
    "N_ANGLES",
    "RealismSpec",
    "noise_table",
    "quantize_angles",
    "sample_index",
]

#: Encoder of the realistic sensor set: 2^17 counts per revolution (17-bit absolute encoder).
ENCODER_COUNTS = 2**17
#: The cutoff of the speed filter of `RealismSpec.realistic_drive`, times the period the
#: improved law is designed for, max(T, 1 ms) (500 1/s at 1 kHz and faster): above its motor
#: loops (alpha = 0.3 / T_d), so that the filter's lag stays out of them, and no faster at a
#: faster rate, where the difference is noisier (resolution / T). Measured at 1 kHz on the
#: 16 corners of +-20 % (seed 0): 300 1/s leaves 3 oscillations at the heavy, soft corners,
#: 500 1/s at most 1, 1000 1/s at most 1 with twice the torque variation (docs/improved.md).
DRIVE_SPEED_FILTER_RATIO = 0.5
#: The paper's arm: its four measured angles q1, q2, theta1, theta2 in the state (the
#: package's order), the speeds dq1 .. dtheta2 the other four. An arm of n joints has 2 n
#: angles, the first half of its state (`quantize_angles`, `RealismSpec.noise_std`).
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
    # Where a sampled controller's speeds come from: "sensor" (the measured speeds, with
    # speed_noise_std) or "difference" (the backward difference of the measured angles,
    # (a_k - a_k-1) / T, filtered as below; a drive with encoders only).
    speed: str = "sensor"
    # 1/s, the cutoff of the first-order low-pass filter on the angle difference
    # (speed: difference), discretised exactly for the sampled input; 0: no filter.
    speed_filter: float = 0.0
    # Samples between the measurement and its torque: 0, the torque computed from y(t_k)
    # is applied from t_k; 1, from t_k+1 (the drive computes during the period).
    delay_samples: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_period) and self.control_period >= 0.0):
            raise ValueError(
                f"realism.control_period must be a finite period >= 0 s (0: continuous), "
                f"got {self.control_period!r}"
            )
        # one limit per joint: the arm's joint count is checked where the arm is known
        # (`Scenario`, `sim.chain_arm`); a list of one value is no arm's
        if len(self.torque_limit) == 1:
            raise ValueError(
                f"realism.torque_limit must be [] or one limit per joint, got {self.torque_limit!r}"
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
        if self.speed not in SPEED_SOURCES:
            raise ValueError(f"realism.speed must be one of {SPEED_SOURCES}, got {self.speed!r}")
        if not (math.isfinite(self.speed_filter) and self.speed_filter >= 0.0):
            raise ValueError(
                f"realism.speed_filter must be a cutoff >= 0 1/s (0: no filter), "
                f"got {self.speed_filter!r}"
            )
        if self.delay_samples not in DELAYS:
            raise ValueError(
                f"realism.delay_samples must be one of {DELAYS}, got {self.delay_samples!r}"
            )
        if self.speed == "difference" and self.speed_noise_std > 0.0:
            raise ValueError(
                "realism.speed_noise_std has no effect with realism.speed: difference (the "
                "speeds come from the encoder's angles): set it to 0, or use speed: sensor"
            )
        if self.speed == "sensor" and self.speed_filter > 0.0:
            raise ValueError(
                "realism.speed_filter filters the angle difference: it needs realism.speed: "
                "difference (or set it to 0)"
            )
        if self.control_period == 0.0 and (
            self.speed != "sensor" or self.speed_filter > 0.0 or self.delay_samples
        ):
            raise ValueError(
                "realism.speed: difference, realism.speed_filter and realism.delay_samples "
                "need realism.control_period > 0: they describe a sampled controller"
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

    def sampling(self) -> Sampling:
        """How a sampled controller samples (`laws.discrete.Sampling`); needs `sampled`."""
        return Sampling(
            period=self.control_period,
            speed=self.speed,
            speed_filter=self.speed_filter,
            delay_samples=self.delay_samples,
            torque_limit=tuple(self.torque_limit),
        )

    def noise_std(self, n_joints: int = 2) -> np.ndarray:
        """Per-state standard deviations of an arm of `n_joints`: its 2 n angles (rad),
        then its 2 n speeds (rad/s)."""
        return np.repeat([self.angle_noise_std, self.speed_noise_std], 2 * n_joints)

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

    @classmethod
    def realistic_drive(cls, control_period: float, torque_limit=()) -> "RealismSpec":
        """A drive with encoders only (the rate study's default): the encoder and angle
        noise of `realistic_sensors`, speeds from the backward difference of the angles
        (filter cutoff `DRIVE_SPEED_FILTER_RATIO / max(control_period, 1 ms)`), and one
        sample of computation delay."""
        return cls(
            control_period=control_period,
            torque_limit=list(torque_limit),
            encoder_resolution=2.0 * math.pi / ENCODER_COUNTS,
            angle_noise_std=1e-5,
            speed="difference",
            speed_filter=DRIVE_SPEED_FILTER_RATIO / max(control_period, MIN_DESIGN_PERIOD),
            delay_samples=1,
        )


# --------------------------------------------------------------------------- #
# Pure functions
# --------------------------------------------------------------------------- #


def quantize_angles(x, resolution: float) -> np.ndarray:
    """The state [q, theta, dq, dtheta] (4 n) with its 2 n angles rounded to the encoder's
    grid (speeds unchanged)."""
    y = np.array(x, dtype=float)
    angles = y.shape[0] // 2
    if resolution > 0.0:
        y[:angles] = np.round(y[:angles] / resolution) * resolution
    return y


def noise_table(seed: int, n_samples: int, std) -> np.ndarray:
    """(n_samples, len(std)) Gaussian noise, row k the noise of control sample k; a
    function of `seed` only (numpy's PCG64), scaled by the per-state `std` (4 n entries,
    `RealismSpec.noise_std`)."""
    std = np.asarray(std, float)
    rng = np.random.default_rng(int(seed))
    return rng.standard_normal((int(n_samples), std.size)) * std


def sample_index(t: float, period: float) -> int:
    """k with t_k = k period <= t < t_{k+1}; a millionth of a period absorbs the
    rounding of the simulator's event times k * period."""
    return math.floor(t / period + 1e-6)
