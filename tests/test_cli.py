"""The `fjr` command line."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fjr_drake import cli

ROOT = Path(__file__).resolve().parents[1]


def test_fjr_run_cli(tmp_path, run_python):
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\ncontroller: baseline\nt_end: 0.2\n")
    run_python("-m", "fjr_drake.cli", "run", "--scenario", scenario, "--out", tmp_path / "o")
    rows = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert rows[0]["label"] == "baseline_short"
    assert (tmp_path / "o" / "runs" / "baseline_short.npz").exists()


def test_fjr_run_says_whether_the_targets_are_met(tmp_path, capsys):
    """A run that goes but misses its targets is flagged on the command line."""
    scenario = tmp_path / "late.yaml"
    # the pulse at 2.3 s, the run ends at 2.5 s: the arm has not settled yet
    scenario.write_text("name: late\ncontroller: proposed\nengine: fused\nt_end: 2.5\n")
    assert cli.main(["run", "--scenario", str(scenario), "--out", str(tmp_path / "o")]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("  targets ")]
    assert lines and lines[0].split() == ["targets", "MISSED:", "final_error", "=", "0.0001812",
                                          ">", "0.0001"]  # fmt: skip


def test_fjr_run_rejects_unknown_keys(tmp_path, run_python):
    scenario = tmp_path / "bad.yaml"
    scenario.write_text("t_end: 0.2\nbackstepping:\n  alpah1: 3.0\n")
    proc = run_python(
        "-m", "fjr_drake.cli", "run", "--scenario", scenario, "--out", tmp_path, check=False
    )
    assert proc.returncode == 2
    assert "alpah1" in proc.stderr


def _fjr_command() -> list[str]:
    exe = shutil.which("fjr")
    return [exe] if exe else [sys.executable, "-m", "fjr_drake.cli"]


def test_fjr_lmi_command_writes_the_design(tmp_path):
    """`fjr lmi` writes the certified design, prints the adversarial check, and compares
    the box with the sector polytopes (timings belong to `fjr bench`, not here)."""
    out = tmp_path / "tmp" / "design.json"
    run = subprocess.run(
        [*_fjr_command(), "lmi", "--out", str(out)], capture_output=True, text=True, check=False
    )
    assert run.returncode == 0, run.stderr
    assert "adversarial check: worst of (9)" in run.stdout
    assert "sectors (8 arcs)" in run.stdout
    data = json.loads(out.read_text())
    assert [r["polytope"] for r in data["polytope_comparison"]] == [
        "box",
        "sectors (8 arcs)",
        "sectors (16 arcs)",
    ]
    assert data["certificate"]["adversarial_eig"] < 0
    for key in (
        "P",
        "Q",
        "gamma",
        "H",
        "D",
        "bounds",
        "vertices",
        "solver",
        "status",
        "certificate",
    ):
        assert key in data
    assert set(data["bounds"]) == {"q2", "dq_max"}
    assert data["status"] == "solved"
    for word in ("gamma", "gain", "solver", "certificate"):
        assert word in run.stdout


def test_cli_lmi_with_scenario_and_gamma(tmp_path, capsys):
    scenario = tmp_path / "s.yaml"
    scenario.write_text("design:\n  dq_max: [6, 6]\n  solver: csdp\n")
    out = tmp_path / "d.json"
    argv = ["lmi", "--scenario", str(scenario), "--gamma", "3", "--no-compare", "--out", str(out)]
    assert cli.main(argv) == 0
    data = json.loads(out.read_text())
    assert data["gamma"] == 3.0 and data["solver"] == "csdp"
    assert data["bounds"]["dq_max"] == [6.0, 6.0]
    # A design that cannot be made is an error like any other: one line, exit 2.
    assert cli.main(["lmi", "--gamma", "0.5", "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fjr lmi: error: infeasible design [") and err.count("\n") == 1
    assert not (tmp_path / "x.json").exists()
    assert cli.main(["lmi", "--scenario", str(tmp_path / "missing.yaml"), "--out", str(out)]) == 2


def test_cli_lmi_period_designs_by_the_improved_laws_rule(tmp_path, capsys):
    """`fjr lmi --period T` goes through the rule a scenario's control period goes through."""
    from fjr_drake.design.period import improved_gains

    out = tmp_path / "d.json"
    assert cli.main(["lmi", "--period", "2e-3", "--no-compare", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    g = improved_gains(control_period=2e-3)
    assert "period rule (compress): T = 0.002 s -> design period T_d = 0.002 s" in text
    assert f"Lambda = {g.lam[0]:.4g}, alpha1 = alpha2 = {g.alpha1:.4g}" in text
    data = json.loads(out.read_text())
    assert data["H"][0][0] == pytest.approx(g.state_weight)
    assert cli.main(["lmi", "--period", "-1", "--no-compare", "--out", str(out)]) == 2
    assert "design period" in capsys.readouterr().err


def test_every_command_is_one_module_of_the_cli_package():
    """`fjr COMMAND` is read and changed in one place: the module `fjr_drake.cli.COMMAND`,
    whose `add_parser` registers it and whose `command` (or, for the sweep's subcommands,
    a function of the same module) runs it."""
    import importlib

    from fjr_drake.cli.main import COMMANDS

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == [m.__name__.rsplit(".", 1)[1] for m in COMMANDS]
    for name, command_parser in sub.choices.items():
        module = importlib.import_module(f"fjr_drake.cli.{name}")
        assert command_parser.get_default("func").__module__ == module.__name__
    args = parser.parse_args(["sweep", "replay", "--db", "x.db", "--sample", "1", "--out", "o"])
    assert args.func.__module__ == "fjr_drake.cli.sweep"
