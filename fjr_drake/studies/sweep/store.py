"""The SQLite file of one sweep: its configuration and one row per sample.

WAL journal; table `samples` has one row per sample, table `config` holds the
sweep's configuration. Re-running the same command skips the finished
samples; a larger --samples extends the sweep; any other difference in the
configuration is refused with the key that differs. Committed rows are
durable (WAL, `synchronous=NORMAL`: safe against a killed process; the last
transactions may be lost only to an OS crash or power cut).
"""

from __future__ import annotations

import contextlib
import json
import math
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

from fjr_drake.studies.sweep.config import (
    FORMAT,
    SweepConfig,
    config_differences,
    config_value,
)

__all__ = ["SweepStore"]


_SCHEMA = """
CREATE TABLE IF NOT EXISTS config (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS samples (
    sample_id INTEGER PRIMARY KEY,
    seed INTEGER NOT NULL,
    controller TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    error TEXT NOT NULL,
    params_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL,
    wall_s REAL NOT NULL,
    finished_utc TEXT NOT NULL
);
"""


class SweepStore:
    """One sweep's SQLite file: `config` (key, value) and `samples` (one row per sample)."""

    def __init__(self, path: str | Path, create: bool = True):
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise FileNotFoundError(f"sweep DB not found: {self.path}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=NORMAL")
            if create:
                self._conn.executescript(_SCHEMA)
            tables = {r[0] for r in self._conn.execute("SELECT name FROM sqlite_master")}
        except sqlite3.DatabaseError as exc:
            raise ValueError(f"{self.path} is not a sweep DB: {exc}") from None
        if not {"config", "samples"} <= tables:
            self._conn.close()
            raise ValueError(f"{self.path} is not a sweep DB (no `config` and `samples` tables)")

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- config ------------------------------------------------------------ #

    def meta(self) -> dict[str, str]:
        return dict(self._conn.execute("SELECT key, value FROM config"))

    def config(self) -> SweepConfig:
        meta = self.meta()
        if "config_json" not in meta:
            raise ValueError(f"{self.path} holds no sweep configuration")
        return SweepConfig.from_json(meta["config_json"])

    def open_sweep(self, config: SweepConfig, samples: int) -> None:
        """Record `config` in a new DB, or check it against the DB's; extend N if larger."""
        with self._transaction():  # BEGIN IMMEDIATE: read and write under one lock
            meta = self.meta()
            if "config_json" not in meta:
                from importlib.metadata import version

                from fjr_drake import __version__

                values = {
                    "format": str(FORMAT),
                    "config_json": config.to_json(),
                    "created_utc": _now(),
                    "fjr_drake_version": __version__,
                    "drake_version": version("drake"),
                    "samples": str(samples),
                }
            else:
                stored = json.loads(meta["config_json"])
                if stored.get("format") != FORMAT:
                    raise ValueError(
                        f"{self.path} was written by sweep format {stored.get('format')}, "
                        f"this is format {FORMAT}; use another --db"
                    )
                self._check_same(SweepConfig.from_json(meta["config_json"]), config)
                values = {"samples": str(max(samples, int(meta.get("samples", 0))))}
            self._conn.executemany(
                "INSERT OR REPLACE INTO config (key, value) VALUES (?, ?)", values.items()
            )

    def _check_same(self, stored: SweepConfig, new: SweepConfig) -> None:
        a, b = stored.identity(), new.identity()
        # Shallow keys first: a different --seed says so before the scenario's details.
        diffs = sorted(config_differences(a, b), key=lambda d: (d.count("."), d))
        if diffs:
            shown = "; ".join(
                f"{d} is {config_value(a, d)!r} in the DB but {config_value(b, d)!r} here"
                for d in diffs[:3]
            )
            more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
            raise ValueError(
                f"{self.path} holds a sweep with another configuration: {shown}{more}. "
                "Re-run with the DB's options to resume it, or use another --db."
            )

    # -- samples ----------------------------------------------------------- #

    def done_ids(self) -> set[int]:
        return {r[0] for r in self._conn.execute("SELECT sample_id FROM samples")}

    def put(self, rows: list[dict]) -> None:
        """Insert rows in one transaction, committed on return."""
        now = _now()
        with self._transaction():
            self._conn.executemany(
                "INSERT OR REPLACE INTO samples (sample_id, seed, controller, status, error, "
                "params_json, metrics_json, wall_s, finished_utc) VALUES (?,?,?,?,?,?,?,?,?)",
                [
                    (
                        r["sample_id"],
                        r["seed"],
                        r["controller"],
                        r["status"],
                        r["error"],
                        json.dumps(r["params"], sort_keys=True, allow_nan=False),
                        json.dumps(r["metrics"], sort_keys=True, allow_nan=False),
                        r["wall_s"],
                        now,
                    )
                    for r in rows
                ],
            )

    def rows(self) -> list[dict]:
        """All rows, by sample_id; JSON nulls (non-finite metrics) read back as nan."""
        out = []
        for sid, seed, ctrl, status, error, params, metrics, wall in self._conn.execute(
            "SELECT sample_id, seed, controller, status, error, params_json, metrics_json, "
            "wall_s FROM samples ORDER BY sample_id"
        ):
            metrics = {k: (math.nan if v is None else v) for k, v in json.loads(metrics).items()}
            out.append(
                dict(
                    sample_id=sid,
                    seed=seed,
                    controller=ctrl,
                    status=status,
                    error=error,
                    params=json.loads(params),
                    metrics=metrics,
                    wall_s=wall,
                )
            )
        return out

    @contextlib.contextmanager
    def _transaction(self):
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
