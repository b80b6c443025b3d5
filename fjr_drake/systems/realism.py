"""The realism models as Drake systems: encoder, seeded sensor noise (a sampled
controller holds its own torque: `systems.controllers.DiscreteController`).

Thin wrappers over the pure functions of `fjr_drake.scenario.realism`, which
also documents the timing and the noise model.
"""

from __future__ import annotations

from pydrake.systems.framework import BasicVector, LeafSystem

from fjr_drake.model.dynamics import N_STATE
from fjr_drake.scenario.realism import noise_table, quantize_angles, sample_index

__all__ = ["EncoderQuantizer", "SensorNoise"]


class EncoderQuantizer(LeafSystem):
    """Rounds the 2 n angles of the state "x" (4 n: [q, theta, dq, dtheta]; the paper's
    arm: 8) to multiples of `resolution` (rad): "y"."""

    def __init__(self, resolution: float, size: int = N_STATE):
        super().__init__()
        self.resolution = float(resolution)
        self.input_port = self.DeclareVectorInputPort("x", size)
        self.output_port = self.DeclareVectorOutputPort("y", size, self._calc)

    def _calc(self, context, output):
        output.SetFromVector(quantize_angles(self.input_port.Eval(context), self.resolution))


class SensorNoise(LeafSystem):
    """Seeded Gaussian measurement noise on the 4 n states (one `std` each), one sample
    per `period`, held.

    Output "noise" at time t is row `sample_index(t, period)` of
    `noise_table(seed, ...)`, a function of the time alone (no state: nothing
    for a context to re-randomise). The table covers [0, t_end].
    """

    def __init__(self, std, period: float, t_end: float, seed: int):
        super().__init__()
        self.period = float(period)
        n = sample_index(t_end, self.period) + 2
        self._table = noise_table(seed, n, std)
        self.output_port = self.DeclareVectorOutputPort(
            "noise",
            BasicVector(self._table.shape[1]),
            self._calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def _calc(self, context, output):
        k = min(sample_index(context.get_time(), self.period), len(self._table) - 1)
        output.SetFromVector(self._table[k])
