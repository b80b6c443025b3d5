"""Replay one sample of a sweep as an ordinary scenario, and compare it with its row."""

from __future__ import annotations

import math
from pathlib import Path

from fjr_drake.scenario.scenario import Scenario
from fjr_drake.studies.sweep.config import STATUS_FAILED, STATUS_OK, STORED_METRICS, draw_factors
from fjr_drake.studies.sweep.store import SweepStore

__all__ = ["replay_differences", "replay_scenario"]


def replay_scenario(db: str | Path, k: int) -> tuple[Scenario, dict | None]:
    """Sample k of the sweep in `db` as an ordinary scenario, and its stored row (if run).

    The factors are redrawn from the sample's seed and checked against the
    stored ones, so `simulate(scenario)` (or `fjr run`) repeats the sample
    exactly.
    """
    if not (isinstance(k, int) and k >= 0):
        raise ValueError(f"--sample must be an integer >= 0, got {k!r}")
    with SweepStore(db, create=False) as store:
        config = store.config()
        stored = next((r for r in store.rows() if r["sample_id"] == k), None)
    factors = draw_factors(config, k)
    if stored is not None and stored["params"]["factors"] != factors:
        raise ValueError(
            f"sample {k}: the factors redrawn from its seed differ from the stored ones "
            f"({factors} != {stored['params']['factors']}); the DB was written by another version"
        )
    return config.sample_scenario(k, factors), stored


def replay_differences(stored: dict, row: dict) -> list[str]:
    """Where a replayed `analysis.evaluate` row differs from the stored sample (empty: same)."""
    diffs = []
    status = STATUS_OK if row["ok"] else STATUS_FAILED
    if status != stored["status"]:
        diffs.append(f"status {status!r} != stored {stored['status']!r}")
    for name in STORED_METRICS:
        a, b = row.get(name), stored["metrics"].get(name)
        a = math.nan if a is None else a
        b = math.nan if b is None else b
        if not (a == b or (math.isnan(a) and math.isnan(b))):
            diffs.append(f"{name} = {a!r} != stored {b!r}")
    return diffs
