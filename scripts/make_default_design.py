"""Regenerate fjr_drake/data/default_design.json, the design of the default controller.

    python scripts/make_default_design.py [--out PATH]

It solves the default `DesignSpec` (Drake, Clarabel), verifies it, and writes
the JSON that `fjr_drake.design.result.default_design()` loads, so that the paper's
experiment needs no solver. tests/design/test_result.py re-solves it and compares.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fjr_drake.design.sdp import solve_design
from fjr_drake.design.spec import DEFAULT_DESIGN_PATH, DesignSpec


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_DESIGN_PATH, help="JSON file to write")
    args = parser.parse_args(argv)
    design = solve_design(DesignSpec())
    path = design.save(args.out)
    print(design.summary())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
