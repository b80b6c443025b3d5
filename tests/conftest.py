"""Shared fixtures: the paper's runs are simulated once per session."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def paper_runs(tmp_path_factory):
    """`fjr paper` once per session: ({label: metric row}, its output directory)."""
    from fjr_drake.studies.paper import run_paper

    out = tmp_path_factory.mktemp("paper")
    rows = run_paper(out, workers=2, progress=False)
    return {row["label"]: row for row in rows}, out


@pytest.fixture(scope="session")
def design():
    """The default H-infinity design, solved (not loaded from the stored file)."""
    from fjr_drake.design.sdp import solve_design
    from fjr_drake.design.spec import DesignSpec

    return solve_design(DesignSpec())


@pytest.fixture(scope="session")
def gain():
    """The default scenario's H-infinity gain, from the stored design."""
    from fjr_drake.scenario.scenario import Scenario
    from fjr_drake.sim.diagram import load_gain

    return load_gain(Scenario())


@pytest.fixture(scope="session")
def run_python():
    """`run_python(*args, check=True)`: `python ARGS` in the repository root, with the
    non-interactive plot backend; asserts a zero exit status when `check`."""

    def run(*args, check=True):
        env = {**os.environ, "MPLBACKEND": "Agg"}
        proc = subprocess.run(
            [sys.executable, *map(str, args)], cwd=ROOT, env=env, capture_output=True, text=True
        )
        if check:
            assert proc.returncode == 0, proc.stderr[-3000:]
        return proc

    return run


@pytest.fixture(scope="session")
def diverging():
    """Constants of III.C as written that diverge (the defaults before the study of
    docs/paper_robust.md: c22 = 150, k3 = 10, eps1 = 1e-6, eps2 = 0.1): for tests of how a
    failing run is reported."""
    from dataclasses import replace

    from fjr_drake.laws.backstepping import BacksteppingConstants

    return replace(
        BacksteppingConstants.paper_robust_defaults(), c22=150.0, k3=10.0, eps1=1e-6, eps2=0.1
    )
