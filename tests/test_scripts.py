"""Examples stay alive (STYLE.md item 9): every script and CLI command runs, short horizon."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fjr_drake.scenario import Scenario, dump_scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MPLBACKEND": "Agg"}


def _run(*args, check=True):
    proc = subprocess.run(
        [sys.executable, *map(str, args)], cwd=ROOT, env=ENV, capture_output=True, text=True
    )
    if check:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_open_loop_hold_script(tmp_path):
    proc = _run("diagrams/open_loop_hold.py", "--t-end", "0.05", "--out", tmp_path)
    assert (tmp_path / "hold.npz").exists()
    drift = float(proc.stdout.split("max |q - q0| = ")[1].split()[0])
    assert drift < 1e-9


def test_closed_loop_script(tmp_path):
    _run("diagrams/closed_loop.py", "--t-end", "0.2", "--out", tmp_path)
    assert (tmp_path / "runs" / "proposed_nominal.npz").exists()
    assert (tmp_path / "fig1_angles.png").stat().st_size > 10_000
    assert any(tmp_path.glob("block_diagram.*"))


def test_fjr_run_cli(tmp_path):
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\ncontroller: baseline\nt_end: 0.2\n")
    _run("-m", "fjr_drake.cli", "run", "--scenario", scenario, "--out", tmp_path / "o")
    rows = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert rows[0]["label"] == "baseline_short"
    assert (tmp_path / "o" / "runs" / "baseline_short.npz").exists()


def test_fjr_run_rejects_unknown_keys(tmp_path):
    scenario = tmp_path / "bad.yaml"
    scenario.write_text("t_end: 0.2\nbackstepping:\n  alpah1: 3.0\n")
    proc = _run(
        "-m", "fjr_drake.cli", "run", "--scenario", scenario, "--out", tmp_path, check=False
    )
    assert proc.returncode == 2
    assert "alpah1" in proc.stderr


def test_scenario_yaml_round_trip_and_validation(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(dump_scenario(Scenario()))
    assert dump_scenario(load_scenario(path)) == dump_scenario(Scenario())
    path.write_text("plant:\n  stiffness: -0.8\n")
    with pytest.raises(ValueError, match=r"plant\.stiffness"):
        load_scenario(path)
    path.write_text("t_end: soon\n")
    with pytest.raises(ValueError, match="t_end"):
        load_scenario(path)
    path.write_text("disturbance:\n  shape: triangle\n")
    with pytest.raises(ValueError, match=r"disturbance\.shape"):
        load_scenario(path)


SCENARIO_FILES = sorted(
    p.name for p in (ROOT / "scenarios").glob("*.yaml") if not p.name.startswith("uncertainty")
)


@pytest.mark.parametrize("name", SCENARIO_FILES)
def test_shipped_scenarios_load(name):
    load_scenario(ROOT / "scenarios" / name)


@pytest.mark.parametrize("path", ["auto", "fused", "scipy-LSODA"])
def test_time_run_script(path):
    proc = _run("scripts/time_run.py", "--path", path, "--t-end", "0.2")
    assert proc.stdout.startswith(f"{path}: ")
