"""Replay one sample of a sweep as an ordinary scenario, and compare it with its row."""

from __future__ import annotations

import math
from pathlib import Path

from fjr_drake.scenario.scenario import Scenario
from fjr_drake.studies.sweep.config import (
    REPLAY_TOLERANCE,
    STATUS_FAILED,
    STATUS_OK,
    STORED_METRICS,
    draw_factors,
)
from fjr_drake.studies.sweep.store import SweepStore

__all__ = ["replay_differences", "replay_scenario"]


def replay_scenario(db: str | Path, k: int) -> tuple[Scenario, dict | None, str]:
    """Sample k of the sweep in `db` as an ordinary scenario, its stored row (if run), and
    the sweep engine that made the row.

    The factors are redrawn from the sample's seed and checked against the
    stored ones, so `simulate(scenario)` (or `fjr run`) repeats a sample of the
    "drake" engine exactly, and one of the "batched" engine within its
    tolerance (`REPLAY_TOLERANCE`). A sample the DB does not hold is refused (a
    ValueError saying which samples it has): beyond the sweep's N it does not exist,
    below it it has not been run yet.
    """
    if not (isinstance(k, int) and k >= 0):
        raise ValueError(f"--sample must be an integer >= 0, got {k!r}")
    with SweepStore(db, create=False) as store:
        config = store.config()
        requested = int(store.meta().get("samples", 0))
        rows = store.rows()
    stored = next((r for r in rows if r["sample_id"] == k), None)
    if stored is None:
        if k >= requested:
            raise ValueError(
                f"--sample {k}: {db} has no sample {k}: its sweep has {requested} samples, "
                f"0 to {requested - 1}"
            )
        raise ValueError(
            f"--sample {k}: sample {k} of {db} has not been run yet ({len(rows)} of its "
            f"{requested} samples have); re-run the sweep to run it"
        )
    factors = draw_factors(config, k)
    drawn = stored["params"]["factors"] if stored is not None else None
    if drawn and drawn != factors:
        raise ValueError(
            f"sample {k}: the factors redrawn from its seed differ from the stored ones "
            f"({factors} != {drawn}); the DB was written by another version"
        )
    return config.sample_scenario(k, factors), stored, config.engine


def replay_differences(stored: dict, row: dict, engine: str = "drake") -> list[str]:
    """Where a replayed `analysis.evaluate` row differs from the stored sample made by the
    sweep engine `engine`, beyond that engine's tolerance (empty: the same)."""
    tolerance = REPLAY_TOLERANCE[engine]
    diffs = []
    status = STATUS_OK if row["ok"] else STATUS_FAILED
    if status != stored["status"]:
        diffs.append(f"status {status!r} != stored {stored['status']!r}")
    if "in_certified_box" in stored["metrics"]:  # (a DB written before it was stored has none)
        a, b = bool(row["in_certified_box"]), stored["metrics"]["in_certified_box"]
        if a != b:
            diffs.append(f"in_certified_box = {a!r} != stored {b!r}")
    replayed = dict(row)
    if "box_usage" in row:  # stored as its largest fraction; a non-finite one as null (nan)
        # a failed run's fractions come back from metrics.json as null
        usage = max(math.nan if v is None else v for v in row["box_usage"].values())
        replayed["box_usage"] = usage if math.isfinite(usage) else math.nan
    for name in (*STORED_METRICS, "box_usage"):
        if name == "box_usage" and name not in stored["metrics"]:
            continue
        a, b = replayed.get(name), stored["metrics"].get(name)
        a = math.nan if a is None else a
        b = math.nan if b is None else b
        if a == b or (math.isnan(a) and math.isnan(b)):
            continue
        if tolerance is not None and math.isfinite(a) and math.isfinite(b):
            atol, rtol = tolerance[name]
            gap = abs(a - b)
            if gap <= atol or gap <= rtol * max(abs(a), abs(b)):
                continue
            diffs.append(f"{name} = {a!r} != stored {b!r} (beyond abs {atol:g} / rel {rtol:g})")
        else:
            diffs.append(f"{name} = {a!r} != stored {b!r}")
    return diffs
