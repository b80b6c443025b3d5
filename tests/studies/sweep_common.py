"""What the sweep tests (and `scripts/fault_table.py`) share: a short base scenario, a
row's identity, a DB's rows and statuses, a driver's local workers."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import psutil

from fjr_drake.studies.sweep import store as sweep_store

#: The short base run of the sweep tests: 0.3 s, a 0.1 s motion, a 20 N m pulse at 0.15 s.
SHORT_YAML = """\
name: short
t_end: 0.3
trajectory:
  qf: [0.3, 0.2]
  duration: 0.1
disturbance:
  start: 0.15
  amplitude: 20.0
"""


def row_identity(row: dict) -> tuple:
    """What must not depend on workers, drivers, faults, chunks or blocks (wall_s does)."""
    return (
        row["sample_id"],
        row["seed"],
        row["controller"],
        row["status"],
        row["error"],
        json.dumps(row["params"], sort_keys=True),
        json.dumps(row["metrics"], sort_keys=True),
    )


def identities(db) -> dict[int, tuple]:
    """Each stored row's `row_identity`, by sample id."""
    with sweep_store.SweepStore(db, create=False) as store:
        return {r["sample_id"]: row_identity(r) for r in store.rows()}


def statuses(db) -> dict[str, int]:
    """How many rows of the DB have each status."""
    with sqlite3.connect(db, timeout=30) as conn:
        return dict(conn.execute("SELECT status, COUNT(*) FROM samples GROUP BY status"))


def row_count(db) -> int:
    """The DB's rows; 0 while it or its tables do not exist yet."""
    if not Path(db).exists():
        return 0
    try:
        with sqlite3.connect(db, timeout=30) as conn:
            return conn.execute("SELECT COUNT(*) FROM samples").fetchone()[0]
    except sqlite3.OperationalError:  # tables not created yet
        return 0


def local_workers(pid: int) -> list[psutil.Process]:
    """The local Dask worker processes of the `fjr sweep` driver `pid`: its children forked
    from it (the command's own command line, `studies.sweep.local`), or spawned
    (`spawn_main`) where the platform has no fork; not multiprocessing's resource tracker."""
    try:
        driver = psutil.Process(pid)
        children, own = driver.children(recursive=True), driver.cmdline()
    except psutil.Error:
        return []
    found = []
    for child in children:
        try:
            cmdline = child.cmdline()
            if cmdline == own or "spawn_main" in " ".join(cmdline):
                found.append(child)
        except psutil.Error:
            pass
    return found


def dask_command(*args) -> list[str]:
    """The `dask` command line of this interpreter's environment."""
    script = Path(sys.executable).with_name("dask")
    return [str(script), *args] if script.exists() else [sys.executable, "-m", "dask", *args]


def stop_processes(procs) -> None:
    """Stop (process, log) pairs started in sessions of their own: SIGTERM to each
    session, then SIGKILL to those still running after 20 s; the logs closed."""
    for proc, _ in reversed(procs):
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
    for proc, log in procs:
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        log.close()
