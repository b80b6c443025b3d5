"""Every script in diagrams/ and scripts/ runs, with a short horizon."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fjr_drake.design.result import LmiDesign
from fjr_drake.design.spec import (
    DEFAULT_DESIGN_PATH,
)

ROOT = Path(__file__).resolve().parents[1]


def test_open_loop_hold_script(tmp_path, run_python):
    proc = run_python("diagrams/open_loop_hold.py", "--t-end", "0.05", "--out", tmp_path)
    assert (tmp_path / "hold.npz").exists()
    drift = float(proc.stdout.split("max |q - q0| = ")[1].split()[0])
    assert drift < 1e-9


def test_closed_loop_script(tmp_path, run_python):
    """One run, its diagram and its figure, with no warning (it used to draw the paper's
    five-case figures from one run: empty panels, and matplotlib's legend warning)."""
    proc = run_python("diagrams/closed_loop.py", "--t-end", "0.2", "--out", tmp_path)
    assert (tmp_path / "runs" / "proposed_nominal.npz").exists()
    assert (tmp_path / "run.png").stat().st_size > 10_000
    assert any(tmp_path.glob("block_diagram.*"))
    assert not list(tmp_path.glob("fig*.png"))
    assert "Warning" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("path", ["auto", "fused", "scipy-LSODA"])
def test_time_run_script(path, run_python):
    proc = run_python("scripts/time_run.py", "--path", path, "--t-end", "0.2")
    assert proc.stdout.startswith(f"{path}: ")


def test_make_default_design_script_reproduces_the_file(tmp_path):
    out = tmp_path / "default_design.json"
    subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_default_design.py"), "--out", str(out)],
        check=True,
        capture_output=True,
        text=True,
    )
    new, stored = LmiDesign.load(out), LmiDesign.load(DEFAULT_DESIGN_PATH)
    assert new.spec == stored.spec and new.gamma == stored.gamma
    np.testing.assert_allclose(new.P, stored.P, rtol=1e-6)


def test_tradeoff_script_smoke(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "lmi_tradeoff.py"),
            "--quick",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    png = tmp_path / "lmi_tradeoff.png"
    assert png.is_file() and png.stat().st_size > 10_000
    rows = json.loads((tmp_path / "lmi_tradeoff.json").read_text())
    assert len(rows) >= 3
    gains = [r["gain_norm"] for r in sorted(rows, key=lambda r: r["gamma"])]
    assert all(a >= b for a, b in itertools.pairwise(gains))
    assert (tmp_path / "lmi_tradeoff.csv").is_file()


def test_tuning_script_quick(tmp_path, run_python):
    proc = run_python("scripts/tuning.py", "--quick", "--out", tmp_path)
    # d is sqrt(k1 k2) by the rule (the stored design keeps its power of ten, 1000)
    assert "by the rules: d 1341.64, alpha 150, omega 52.5" in proc.stdout
    assert (tmp_path / "tuning.json").exists()


#: The improved law's studies (issue 12): each runs with --quick and writes its JSON.
IMPROVED_SCRIPTS = {
    "improved_steps.py": "steps.json",
    "improved_corners.py": "corners_0.2.json",
    "improved_paper.py": "paper_cases.json",
    "improved_ablation.py": "ablation.json",
    "period_margin.py": "period_margin.json",
    "compressed_certificate.py": "certificate.json",
}


@pytest.mark.parametrize("script", list(IMPROVED_SCRIPTS))
def test_improved_law_scripts_run_quick(script, tmp_path, run_python):
    proc = run_python(f"scripts/{script}", "--quick", "--out", tmp_path)
    path = tmp_path / IMPROVED_SCRIPTS[script]
    assert path.is_file() and f"wrote {path}" in proc.stdout
    rows = json.loads(path.read_text())
    assert rows and "|---" in proc.stdout


def test_arm_table_script_quick(tmp_path, run_python):
    """scripts/arm_table.py (docs/arm.md's table): one arm, a short horizon."""
    proc = run_python("scripts/arm_table.py", "--quick", "--out", tmp_path)
    entries = json.loads((tmp_path / "table.json").read_text())
    assert len(entries) == 1 and set(entries[0]["controllers"]) == {
        "proposed", "improved", "baseline"
    }  # fmt: skip
    assert entries[0]["arm"] in proc.stdout and (tmp_path / "table.md").is_file()


def test_arm_table_tabulates_chain_outputs(tmp_path, run_python):
    """scripts/arm_table.py --chains --summarize: the n-joint table from `fjr paper`'s
    outputs (written here: two controllers' five rows), the worst case per controller."""
    out = tmp_path / "panda"
    out.mkdir()
    rows = [
        {"controller": c, "ok": True, "targets_met": k != 3, "recovery_time": 0.1 * (k + 1),
         "oscillations": k % 3, "final_error": 1e-3 * k, "peak_torque": 10.0 + k,
         "wall_s": 0.5 + k, "target_failures": ["recovery_time = 0.7 s"] if k == 3 else []}
        for c in ("proposed", "baseline") for k in range(5)
    ]  # fmt: skip
    (out / "metrics.json").write_text(json.dumps(rows))
    record = {
        "arm": {"joints": [f"j{i}" for i in range(7)], "mass": [1.0] * 7},
        "design": {"seconds": 61.0, "computed": True, "path": ""},
        "improved": {"refused": "its s-loop is too slow"},
    }
    (out / "arm.json").write_text(json.dumps(record))
    run_python("scripts/arm_table.py", "--chains", "--summarize", "--arms", "panda",
               "--out", tmp_path)  # fmt: skip
    (entry,) = json.loads((tmp_path / "table.json").read_text())
    proposed = entry["controllers"]["proposed"]
    assert entry["joints"] == 7 and proposed["met"] == 4 and proposed["missed"] == ["recovery_time"]
    assert proposed["recovery_s"] == 0.5 and proposed["oscillations"] == 2
    assert proposed["final_error_rad"] == 0.004 and proposed["run_s"] == 4.5
    assert entry["runs_s"] == 2 * sum(0.5 + k for k in range(5))
    table = (tmp_path / "table.md").read_text()
    assert "improved refused: its s-loop is too slow" in table and "| panda | 7 | 61, - |" in table


@pytest.mark.slow  # six commands, and a fresh cache compiles its stepper
def test_fault_table_script_measures_and_compares(tmp_path, run_python):
    """scripts/fault_table.py (README, "Faults"): two input faults on a 3-sample sweep in
    this process; each refused (exit 2, no DB), the corrected command's rows equal the
    undisturbed run's; and a row changed afterwards is reported as differing."""
    import sqlite3

    out = tmp_path / "faults"
    args = ["--samples", "3", "--workers", "0", "--only", "design_file_missing,huge_input"]
    proc = run_python("scripts/fault_table.py", "--out", out, *args)
    table = (out / "fault_table.md").read_text()
    assert table in proc.stdout
    rows = [line for line in table.splitlines() if line.startswith("| `design") or "MB" in line]
    assert len(rows) == 2, table
    for line in rows:
        cells = [c.strip() for c in line.split(" | ")]
        assert cells[2:5:2] == ["2", "no DB"] and cells[-1] == "yes (3 of 3) |", line
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import fault_table
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    bench = fault_table.Bench(out, 3, 0)
    bench.references["default"] = {
        "rows": fault_table.identities(out / "work" / "undisturbed_default.db")
    }
    db = out / "work" / "huge_input.db"
    assert bench.compare(db) == "yes (3 of 3)"
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE samples SET metrics_json = '{}' WHERE sample_id = 1")
    assert bench.compare(db) == "no: 0 missing, 1 differ (samples [1])"


@pytest.mark.slow
def test_tls_rate_script_runs(tmp_path, run_python):
    """scripts/tls_rate.py (README, "Performance"): one round of both kinds of cluster."""
    out = tmp_path / "tls"
    proc = run_python("scripts/tls_rate.py", "--out", out, "--samples", "4", "--rounds", "1")
    summary = json.loads((out / "tls_rate.json").read_text())
    for kind in ("local", "recipe"):
        assert summary[kind]["tls_rate"] > 0 and summary[kind]["plain_rate"] > 0
        assert f"{kind}: TLS " in proc.stdout
    assert (out / "ca.pem").is_file() and (out / "node.pem").is_file()
