"""What the sweep tests share: a short base scenario and a row's identity."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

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
