"""The package's layers: the pure layers load no Drake system, and the contract holds."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "module",
    [
        "fjr_drake.model.dynamics",
        "fjr_drake.model.jet",
        "fjr_drake.laws.backstepping",
        "fjr_drake.laws.baseline",
        "fjr_drake.design.polytope",
        "fjr_drake.analysis.metrics",
    ],
)
def test_pure_layers_import_no_drake_system(module):
    """The model, the laws, the design's algebra and the metrics are plain functions: importing
    them (in a fresh interpreter) loads neither pydrake.systems nor pydrake.multibody."""
    code = (
        f"import sys, {module}\n"
        "bad = sorted(m for m in sys.modules if m.startswith(('pydrake.systems', "
        "'pydrake.multibody')))\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, f"{module} loads {proc.stdout.strip()} {proc.stderr[-500:]}"


def test_public_entry_points():
    import fjr_drake

    for name in ("ArmParams", "FlexibleJointArm", "Scenario", "simulate", "compute_metrics"):
        assert callable(getattr(fjr_drake, name)), name
    assert fjr_drake.solve_design.__module__ == "fjr_drake.design.sdp"


@pytest.mark.skipif(shutil.which("lint-imports") is None, reason="import-linter not installed")
def test_layer_contract_is_kept():
    """`lint-imports` (the contract in pyproject.toml) finds no upward import and no cycle."""
    proc = subprocess.run(["lint-imports"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:]
