"""What the sweep tests share: a short base scenario and a row's identity."""

from __future__ import annotations

import json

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
