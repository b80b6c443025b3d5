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


#: A small chain for the tools' tests: the Panda's joints 2, 4 and 6 (the others welded),
#: the paper's scenario scaled down to 1 s. Its sampled design takes a few seconds (cached
#: in the session's FJR_CACHE_DIR), where the 7-joint arm's takes a minute or more.
SMALL_CHAIN_YAML = """\
name: panda3
controller: proposed
arm:
  model: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  joints: [panda_joint2, panda_joint4, panda_joint6]
  weld: {panda_joint1: 0.0, panda_joint3: 0.0, panda_joint5: 0.0, panda_joint7: 0.785,
         panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  stiffness: [15000.0, 15000.0, 5000.0]
  motor_inertia: [0.2, 0.2, 0.05]
  damping: 0.1
trajectory:
  q0: [-0.785, -2.356, 1.571]
  qf: [-0.3, -1.8, 1.9]
  duration: 0.5
disturbance:
  amplitude: 100.0
  start: 0.6
  duration: 0.01
  shape: pulse
  joints: [0, 1, 2]
  weights: [1.0, 0.8, 0.1]
t_end: 1.0
"""


@pytest.fixture(scope="session")
def small_chain(tmp_path_factory) -> Path:
    """The path of the small chain's scenario (SMALL_CHAIN_YAML); skipped where the
    robot-description package is not installed."""
    from fjr_drake.systems.chain_file import installed_packages

    if "example-robot-data" not in installed_packages():
        pytest.skip("needs example-robot-data (pip install example-robot-data, in the test extra)")
    path = tmp_path_factory.mktemp("chain") / "panda3.yaml"
    path.write_text(SMALL_CHAIN_YAML)
    return path
