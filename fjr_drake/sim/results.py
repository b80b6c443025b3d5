"""What a simulation returns, and how a failing run is stopped and described.

`SimResult` holds the uniform logs of one run (state order
x = [q1, q2, theta1, theta2, dq1, dq2, dtheta1, dtheta2]); `BatchResult` those
of N arms simulated together, with `result(k)` giving arm k as a `SimResult`.
`DivergenceMonitor` is the one monitor both engines install in Drake's
Simulator, and `failure_text` the one way an exception becomes a run's error.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.framework import EventStatus

from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import Scenario

__all__ = ["BatchResult", "DivergenceMonitor", "SimResult", "failure_text"]

#: Longest error text kept from an exception (the last line of Drake's messages is
#: the informative one; some are pages long).
ERROR_CHARS = 300
#: What the monitor returns after a good step, made once: the monitor runs after every
#: step, and each pydrake call costs about 1 us (Drake copies the status it is given).
_SUCCEEDED = EventStatus.Succeeded()


def failure_text(exc: BaseException) -> str:
    """`Type: last non-empty line of the message` (at most ERROR_CHARS characters)."""
    lines = [line for line in str(exc).strip().splitlines() if line.strip()]
    return f"{type(exc).__name__}: {lines[-1][:ERROR_CHARS] if lines else ''}".rstrip(": ")


@dataclass
class DivergenceMonitor:
    """A Simulator monitor that stops a run whose state leaves `bound` (or is not finite),
    or that has spent `budget_s` of wall-clock time; the reason goes to `reasons`.

    `state(root_context)` returns the state vector to check. Call `start()` just
    before advancing: the budget counts from there.
    """

    state: object  # callable: root context -> np.ndarray
    bound: float
    budget_s: float
    system: object  # the system named in Drake's termination status
    reasons: list[str] = field(default_factory=list)
    started: float = 0.0
    # when a list: (time, the root's continuous state) after every step is appended
    record: list | None = None

    def start(self) -> None:
        self.started = time.perf_counter()

    def __call__(self, root_context):
        if self.record is not None:
            self.record.append(
                (root_context.get_time(), root_context.get_continuous_state_vector().CopyToVector())
            )
        x = self.state(root_context)
        if not np.abs(x).max() <= self.bound:  # also catches NaN
            self.reasons.append(f"diverged at t = {root_context.get_time():.4f} s")
        elif time.perf_counter() - self.started > self.budget_s:
            self.reasons.append(f"wall-clock budget of {self.budget_s:g} s spent")
        else:
            return _SUCCEEDED
        return EventStatus.ReachedTermination(self.system, self.reasons[-1])


@dataclass
class SimResult:
    """Logs of one run (uniform `log_period` samples)."""

    scenario: Scenario
    params: ArmParams  # the true plant
    t: np.ndarray  # (N,)
    x: np.ndarray  # (4n, N): q, theta, dq, dtheta (n joints; the paper's arm: 8)
    reference: np.ndarray  # (5n, N): q_d, dq_d, ddq_d, d3q_d, d4q_d
    tau: np.ndarray  # (n, N)
    disturbance: np.ndarray  # (n, N)
    wall_s: float
    ok: bool = True
    error: str = ""
    # A sampled controller's samples (else None): "t" (K,), the times t_k; "y" (8, K), the
    # measured state it read; "reference" (10, K); "u" (2, K), the torque it held over
    # [t_k, t_k+1) (before the actuator's saturation, which it already respects).
    samples: dict | None = None

    @property
    def n_joints(self) -> int:
        return self.x.shape[0] // 4

    @property
    def q(self) -> np.ndarray:
        return self.x[0 : self.n_joints]

    @property
    def dq(self) -> np.ndarray:
        n = self.n_joints
        return self.x[2 * n : 3 * n]

    @property
    def q_desired(self) -> np.ndarray:
        return self.reference[0 : self.n_joints]

    def save_npz(self, path: str | Path) -> Path:
        """`t`, `x`, `q_desired`, `tau`, `disturbance`, `reference` and a `params` JSON string;
        a sampled run also `sample_t`, `sample_y`, `sample_reference`, `sample_u`."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        extra = {f"sample_{k}": v for k, v in (self.samples or {}).items()}
        np.savez_compressed(
            path,
            **extra,
            t=self.t,
            x=self.x,
            q_desired=self.q_desired,
            tau=self.tau,
            disturbance=self.disturbance,
            reference=self.reference,
            params=json.dumps(
                {
                    "plant": self.params.to_dict(),
                    "scenario": asdict(self.scenario.plant),
                    "label": self.scenario.label,
                    "controller": self.scenario.controller,
                }
            ),
        )
        return path


@dataclass
class BatchResult:
    """Logs of N arms run together: t (T,), x (N, 4n, T), tau (N, n, T), reference (5n, T)."""

    scenario: Scenario
    params: list[ArmParams]
    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    reference: np.ndarray
    disturbance: np.ndarray
    wall_s: float
    ok: bool
    error: str
    # Per arm: why arm k failed ("" if it did not), when the arms are integrated each on
    # its own (the stepped engine); None: the batch fails or succeeds as one (`ok`, `error`).
    failures: list[str] | None = None
    stopped: str = ""  # what stopped the whole batch (e.g. the wall-clock budget)

    def result(self, k: int) -> SimResult:
        """Arm k as a `SimResult`, so that metrics, plots and files work unchanged."""
        x = self.x[k]
        ok, error = self.ok, self.error
        if self.failures is not None:
            reason = self.failures[k] or self.stopped
            ok, error = not reason, reason
        if ok and not np.all(np.isfinite(x)):
            ok, error = False, "non-finite state"
        return SimResult(
            self.scenario, self.params[k], self.t, x, self.reference, self.tau[k],
            self.disturbance, wall_s=self.wall_s / len(self.params), ok=ok, error=error,
        )  # fmt: skip
