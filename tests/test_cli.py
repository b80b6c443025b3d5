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
    out = capsys.readouterr().out.splitlines()
    verdict = [x for x in out if x.startswith("verdict: ")]
    # the final error is 1.812e-4 rad to within the fused engine's integration error
    # (its 4th digit moved with the stepper's defaults, issue 23)
    (line,) = verdict
    assert line.startswith("verdict: targets MISSED: final_error = ") and line.endswith(" > 0.0001")
    assert float(line.split(" = ")[1].split(" >")[0]) == pytest.approx(1.812e-4, abs=1e-6)
    line = next(x for x in out if x.lstrip().startswith("final error"))
    assert line.split()[-2:] == ["0.0001:", "MISSED"]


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


def _same_row(a: dict, b: dict) -> dict:
    """Where two metric rows differ, but for the wall-clock time (empty: the same run)."""
    return {
        k: (a.get(k), b.get(k))
        for k in a.keys() | b.keys()
        if k != "wall_s" and a.get(k) != b.get(k)
    }


def test_fjr_papers_scenario_json_reads_back_and_repeats_the_run(paper_runs, tmp_path):
    """out/scenario.json (its `simulator` was a Python repr) loads as a scenario: as the
    base of `fjr paper` it gives the experiment's runs, `fjr run` with it repeats the
    nominal run of the paper's law bit for bit, and `fjr sweep` takes it as its base."""
    from fjr_drake.scenario.scenario import (
        PAPER_CONTROLLERS,
        Scenario,
        dump_scenario,
        load_scenario,
        paper_cases,
    )

    rows, out = paper_runs
    path = out / "scenario.json"
    json.loads(path.read_text())  # still JSON
    base = load_scenario(path)
    assert [dump_scenario(s) for s in paper_cases(base, PAPER_CONTROLLERS)] == [
        dump_scenario(s) for s in paper_cases(Scenario(), PAPER_CONTROLLERS)
    ]
    assert cli.main(["run", "--scenario", str(path), "--out", str(tmp_path / "run")]) == 0
    row = json.loads((tmp_path / "run" / "metrics.json").read_text())[0]
    assert row["label"] == "proposed_nominal"
    assert _same_row(row, json.loads(json.dumps(rows["proposed_nominal"]))) == {}
    db = tmp_path / "s.db"
    sweep = ["sweep", "--scenario", str(path), "--samples", "1", "--workers", "0"]
    assert cli.main([*sweep, "--db", str(db), "--no-progress"]) == 0


def test_fjr_run_shows_the_run_and_takes_the_common_overrides(tmp_path, capsys):
    """`fjr run` prints each metric with its unit and target and the verdict, writes a
    figure of the run, takes --controller, --t-end and --engine, and its scenario.yaml
    is the scenario as run: given back to `fjr run`, the same metrics."""
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\ncontroller: baseline\nt_end: 0.2\n")
    out = tmp_path / "o"
    argv = ["run", "--scenario", str(scenario), "--out", str(out)]
    assert cli.main([*argv, "--controller", "improved", "--t-end", "0.3", "--engine", "fused"]) == 0
    text = capsys.readouterr().out
    assert "improved_short: ok; 0.3 s simulated" in text and "(engine fused)" in text
    assert "  RMS tracking error" in text and "N m/s" in text
    assert "  final error " in text and "<= 0.0001: met" in text
    # the run ends before the pulse: the metrics after it are not judged, never "met"
    assert "<= 0.3: not judged" in text and "before the disturbance" in text
    assert text.splitlines()[-2].startswith("verdict: targets met where judged; not judged")
    assert (out / "run.png").stat().st_size > 20_000
    row = json.loads((out / "metrics.json").read_text())[0]
    assert row["label"] == "improved_short" and row["controller"] == "improved"
    from fjr_drake.scenario.scenario import load_scenario

    again = load_scenario(out / "scenario.yaml")
    assert (again.controller, again.t_end, again.engine) == ("improved", 0.3, "fused")
    back = tmp_path / "back"
    assert cli.main(["run", "--scenario", str(out / "scenario.yaml"), "--out", str(back)]) == 0
    assert _same_row(json.loads((back / "metrics.json").read_text())[0], row) == {}
    # an override the scenario's checks refuse is one line naming the option
    assert cli.main([*argv, "--t-end", "-1"]) == 2
    assert "fjr run: error: --t-end -1.0: t_end must be > 0" in capsys.readouterr().err


def test_fjr_run_verdict_names_what_is_missed(tmp_path, capsys):
    """The paper's nominal case: III.C as written (`--controller paper_robust`, its
    bounding constants as `fjr paper` takes them) misses the peak torque, the paper's
    law meets every target."""
    paper = ROOT / "scenarios" / "nominal.yaml"
    argv = ["run", "--scenario", str(paper), "--out", str(tmp_path / "o")]
    assert cli.main([*argv, "--controller", "paper_robust"]) == 0
    verdict = [line for line in capsys.readouterr().out.splitlines() if line.startswith("verdict")]
    assert verdict[0].startswith("verdict: targets MISSED: ") and "peak_torque = 519" in verdict[0]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "verdict: targets met\n" in text
    assert (
        "(replaced the previous run's files in" in text and "runs/paper_robust_nominal.npz" in text
    )


def test_fjr_run_into_an_earlier_runs_out_leaves_none_of_its_files(tmp_path):
    short = tmp_path / "short.yaml"
    short.write_text("name: short\nt_end: 0.2\n")
    out = tmp_path / "o"
    (out / "runs").mkdir(parents=True)
    mine = out / "runs" / "my_own.npz"  # not a file of fjr run: kept
    mine.write_bytes(b"")
    for controller in ("baseline", "proposed"):
        argv = ["run", "--scenario", str(short), "--out", str(out), "--controller", controller]
        assert cli.main(argv) == 0
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["my_own.npz", "proposed_short.npz"]
    assert [r["label"] for r in json.loads((out / "metrics.json").read_text())] == [
        "proposed_short"
    ]


def test_fjr_paper_lists_every_row_and_file_and_describes_its_own_controllers(tmp_path, capsys):
    """On another arm (the Acrobot, a short run): every row on the console (the
    baseline's too), every file written on the last line; metrics.md describes only
    the controllers of its table and says why the others are absent; scenario.json
    repeats the nominal run of the paper's law on that arm."""
    import yaml

    data = yaml.safe_load((ROOT / "scenarios" / "acrobot_flexible.yaml").read_text())
    data.update(t_end=2.6)  # the pulse at 2.3 s and 0.3 s after it (the design as the file's)
    scenario = tmp_path / "acrobot_short.yaml"
    scenario.write_text(yaml.safe_dump(data))
    out = tmp_path / "paper"
    argv = ["paper", "--scenario", str(scenario), "--out", str(out), "--workers", "1"]
    assert cli.main(argv) == 0  # one worker: in this process, no interpreters to start
    lines = capsys.readouterr().out.splitlines()
    rows = json.loads((out / "metrics.json").read_text())
    assert len(rows) == 15  # proposed, baseline and improved on the five plants
    for row in rows:
        assert any(line.startswith(f"  {row['label']} ") for line in lines), row["label"]
    last = lines[-1]
    assert last.startswith(f"wrote {out}/: ")
    for path in out.iterdir():
        assert f" {path.name}" in last, path.name
    text = (out / "metrics.md").read_text()
    assert "`paper_robust` is not in the table: " in text and "`improved` is not" not in text
    assert "III.C as written;" not in text and "disturbance observers" in text
    assert "Targets (proposed, improved): " in text and "scaled to this one" in text
    again = tmp_path / "again"
    assert cli.main(["run", "--scenario", str(out / "scenario.json"), "--out", str(again)]) == 0
    row = json.loads((again / "metrics.json").read_text())[0]
    assert _same_row(row, next(r for r in rows if r["label"] == "proposed_nominal")) == {}


def test_a_conventional_command_line(capsys):
    """`fjr --version`; a bare `fjr` prints the help; `--debug` after the command too;
    every command and subcommand has a description, shows its options' defaults, prints
    no `%%`, and explains the controller names where it offers them."""
    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0
    from fjr_drake import __version__

    assert capsys.readouterr().out.startswith(f"fjr_drake {__version__} (drake ")
    assert cli.main([]) == 0
    assert "COMMAND" in capsys.readouterr().out
    parser = cli.build_parser()
    assert parser.parse_args(["run", "--scenario", "s", "--out", "o", "--debug"]).debug is True
    assert parser.parse_args(["--debug", "run", "--scenario", "s", "--out", "o"]).debug is True
    assert parser.parse_args(["run", "--scenario", "s", "--out", "o"]).debug is False
    with pytest.raises(FileNotFoundError):  # --debug: the traceback, not the one line
        cli.main(["run", "--scenario", "missing.yaml", "--out", "o", "--debug"])

    def commands(p, name="fjr"):
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for verb, child in action.choices.items():
                    yield f"{name} {verb}", child
                    yield from commands(child, f"{name} {verb}")

    for name, command in commands(parser):
        text = command.format_help()
        assert command.description, name
        assert "%%" not in text, name
        formatter = command.formatter_class(prog=name)
        for action in command._actions:
            shown = action.default not in (None, False, argparse.SUPPRESS)
            if action.option_strings and shown and action.dest != "help":
                assert "default" in formatter._expand_help(action), (name, action.dest)
        if "--controller" in text:
            assert "ce: Theorem 1 alone" in " ".join(text.split()), name


def test_an_unknown_key_names_the_closest_one(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("t_end: 0.2\nbackstepping:\n  alpah1: 3.0\n")
    assert cli.main(["run", "--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"fjr run: error: {bad}:3: unknown key 'backstepping.alpah1'; did you mean 'alpha1'?\n"
    )
