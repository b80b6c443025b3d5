"""Monte Carlo sweeps: sampling, resume, Dask, replay, report, the batched engine."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
from pydrake.common import RandomGenerator
from pydrake.common.schema import Gaussian
from sweep_common import dask_command, row_identity, stop_processes

from fjr_drake.cli import build_parser, curve_samples, main
from fjr_drake.cli import sweep as sweep_cli
from fjr_drake.scenario.scenario import load_scenario
from fjr_drake.scenario.uncertainty import (
    FACTORS,
    Uncertainty,
    load_uncertainty,
    uncertainty_from_yaml,
)
from fjr_drake.studies.sweep import config as sweep_config
from fjr_drake.studies.sweep import curve as sweep_curve
from fjr_drake.studies.sweep import driver, replay, worker
from fjr_drake.studies.sweep import report as sweep_report
from fjr_drake.studies.sweep import store as sweep_store

ROOT = Path(__file__).resolve().parents[2]


ENV = {**os.environ, "MPLBACKEND": "Agg"}


N, SEED, LEVEL = 4, 7, 0.3


def _db_rows(db) -> list[dict]:
    with sweep_store.SweepStore(db, create=False) as store:
        return store.rows()


@pytest.fixture(scope="module")
def config(short_yaml) -> sweep_config.SweepConfig:
    scenario = load_scenario(short_yaml)
    return sweep_config.SweepConfig(SEED, "proposed", scenario, Uncertainty.uniform(LEVEL))


@pytest.fixture(scope="module")
def local_db(tmp_path_factory, config) -> Path:
    """The reference sweep: N samples, serially in this process."""
    db = tmp_path_factory.mktemp("local") / "sweep.db"
    done = driver.run_sweep(db, N, config, workers=0, progress=False)
    assert (done.ran, done.skipped, done.failed) == (N, 0, 0)
    return db


@pytest.fixture
def loopback_cluster(tmp_path):
    """A `dask scheduler` and two `dask worker` processes on 127.0.0.1; always stopped."""
    from distributed import Client

    procs = []

    def start(*args):
        log = open(tmp_path / f"dask{len(procs)}.log", "w")
        procs.append(
            (
                subprocess.Popen(
                    dask_command(*args), stdout=log, stderr=log, env=ENV, start_new_session=True
                ),
                log,
            )
        )

    try:
        info = tmp_path / "scheduler.json"
        start(
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(info),
        )
        deadline = time.monotonic() + 60
        while not (info.exists() and info.read_text().strip()):
            assert time.monotonic() < deadline, "dask scheduler did not start"
            assert procs[0][0].poll() is None, (tmp_path / "dask0.log").read_text()
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            start("worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1")
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        yield address
    finally:
        stop_processes(procs)


def test_sampling_is_deterministic_and_follows_the_model():
    seeds = [sweep_config.sample_seed(SEED, k) for k in range(50)]
    assert seeds == [sweep_config.sample_seed(SEED, k) for k in range(50)]
    assert len(set(seeds)) == 50 and all(0 <= s < 2**32 for s in seeds)
    assert sweep_config.sample_seed(SEED + 1, 0) != seeds[0]

    model = load_uncertainty(ROOT / "scenarios" / "uncertainty_20.yaml")
    draws = [model.sample(RandomGenerator(s)) for s in seeds]
    assert draws == [model.sample(RandomGenerator(s)) for s in seeds]
    assert all(list(d) == list(FACTORS) for d in draws)
    for name in ("mass", "stiffness"):
        values = [d[name] for d in draws]
        assert 0.8 <= min(values) < 0.9 and 1.1 < max(values) < 1.2
    # The sampled plant is the nominal one scaled (docs/paper.md): inertias follow the masses.
    params = model.sample_params(RandomGenerator(seeds[0]))
    assert params.I1 / params.m1 == pytest.approx(0.3**2 / 12)

    # A Gaussian factor is truncated at min_factor by redrawing, never clipped.
    wide = Uncertainty(mass=Gaussian(0.3, 1.0), min_factor=0.1)
    masses = [wide.sample(RandomGenerator(s))["mass"] for s in seeds]
    assert min(masses) >= 0.1 and 0.1 not in masses

    with pytest.raises(ValueError, match="masss"):
        uncertainty_from_yaml("masss: !Uniform {min: 0.8, max: 1.2}\n")
    with pytest.raises(ValueError, match=r"uncertainty\.stiffness"):
        uncertainty_from_yaml("stiffness: !Uniform {min: 0.0, max: 1.2}\n")
    with pytest.raises(ValueError, match="level"):
        Uncertainty.uniform(1.0)


def test_same_seed_same_rows_whatever_the_workers_and_chunks(tmp_path, config, local_db):
    reference = [row_identity(r) for r in _db_rows(local_db)]
    assert [r[0] for r in reference] == list(range(N))
    # Replayed draws equal the stored ones, and the controller kept the nominal model.
    assert all(
        r["params"]["factors"] == sweep_config.draw_factors(config, r["sample_id"])
        for r in _db_rows(local_db)
    )
    # Two worker processes, three samples per task: the same rows.
    db = tmp_path / "dask.db"
    done = driver.run_sweep(db, N, config, workers=2, chunk_size=3, progress=False)
    assert done.workers == 2 and done.ran == N
    assert [row_identity(r) for r in _db_rows(db)] == reference
    # One chunk in another order, in this process.
    rows = {r["sample_id"]: r for r in worker.run_chunk(config.to_json(), [3, 1])}
    assert row_identity(rows[3]) == reference[3] and row_identity(rows[1]) == reference[1]


def test_resume_after_sigkill_has_every_row_once(tmp_path, short_yaml):
    db, n = tmp_path / "resume.db", 24
    cmd = [
        sys.executable,
        "-m",
        "fjr_drake.cli",
        "sweep",
        "--samples",
        str(n),
        "--db",
        str(db),
        "--seed",
        "3",
        "--scenario",
        str(short_yaml),
        "--workers",
        "2",
        "--chunk-size",
        "1",
        "--no-progress",
    ]
    # Its own session, so that the SIGKILL reaches the driver and its Dask workers.
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=ENV,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 120
        done = 0
        while done < 2:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "the sweep committed no row in 120 s"
            time.sleep(0.02)
            if db.exists():
                with sqlite3.connect(db, timeout=10) as conn:
                    try:
                        done = conn.execute("SELECT COUNT(*) FROM samples").fetchone()[0]
                    except sqlite3.OperationalError:  # tables not created yet
                        done = 0
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stderr.close()
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    before = {r["sample_id"]: r for r in _db_rows(db)}
    assert 2 <= len(before) < n, "the sweep finished before it was killed"

    rerun = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert f"{len(before)} were already done" in rerun.stdout
    with sqlite3.connect(db) as conn:
        ids = [r[0] for r in conn.execute("SELECT sample_id FROM samples ORDER BY sample_id")]
        stamps = dict(conn.execute("SELECT sample_id, finished_utc FROM samples"))
    assert ids == list(range(n))
    after = {r["sample_id"]: r for r in _db_rows(db)}
    for k, row in before.items():  # the finished samples were kept, not re-run
        assert after[k] == row
    assert len(set(stamps)) == n


def test_a_command_that_does_not_match_the_db_is_refused(tmp_path, short_yaml, local_db, capsys):
    db = tmp_path / "copy.db"
    shutil.copy(local_db, db)
    base = [
        "sweep",
        "--db",
        str(db),
        "--scenario",
        str(short_yaml),
        "--level",
        str(LEVEL),
        "--workers",
        "0",
        "--no-progress",
    ]
    assert main([*base, "--samples", str(N), "--seed", str(SEED + 1)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fjr sweep: error:") and "seed is 7 in the DB but 8 here" in err
    assert main([*base, "--samples", str(N), "--seed", str(SEED), "--controller", "baseline"]) == 2
    assert "controller is 'proposed' in the DB but 'baseline' here" in capsys.readouterr().err
    assert (
        main(
            [
                "sweep",
                "--db",
                str(db),
                "--samples",
                str(N),
                "--seed",
                str(SEED),
                "--workers",
                "0",
                "--level",
                str(LEVEL),
            ]
        )
        == 2
    )
    assert "scenario.t_end is 0.3 in the DB but 4.0 here" in capsys.readouterr().err
    # The same command is a no-op; a larger N extends the sweep by the missing samples only.
    assert main([*base, "--samples", str(N), "--seed", str(SEED)]) == 0
    assert f"all {N} samples were already done" in capsys.readouterr().out
    assert main([*base, "--samples", str(N + 1), "--seed", str(SEED)]) == 0
    assert "1 samples run (0 failed runs)" in capsys.readouterr().out
    assert [r["sample_id"] for r in _db_rows(db)] == list(range(N + 1))
    assert main(["sweep", "--db", str(db)]) == 2
    assert "--samples and --db are required" in capsys.readouterr().err


def test_failed_samples_are_recorded_and_the_sweep_goes_on(
    tmp_path, config, monkeypatch, diverging
):
    real = worker.make_simulator

    def crash_on_sample_1(scenario, **kwargs):
        if scenario.name == "sample000001":
            raise RuntimeError("injected crash\nin the simulator factory")
        return real(scenario, **kwargs)

    monkeypatch.setattr(worker, "make_simulator", crash_on_sample_1)
    db = tmp_path / "crash.db"
    done = driver.run_sweep(db, 3, config, workers=0, progress=False)
    assert (done.ran, done.failed) == (3, 1)
    rows = _db_rows(db)
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert rows[1]["error"] == "RuntimeError: in the simulator factory"
    assert rows[1]["params"]["factors"] == sweep_config.draw_factors(config, 1)  # still recorded
    assert all(math.isnan(v) for v in rows[1]["metrics"].values())
    assert sweep_report.judge(rows[1]) == ["run failed: RuntimeError: in the simulator factory"]
    monkeypatch.undo()

    # III.C as written with the constants before its study diverges: Drake's monitor
    # stops the run, the row says why.
    diverging = replace(
        config,
        controller="paper_robust",
        scenario=replace(config.scenario, backstepping=diverging),
    )
    db = tmp_path / "diverge.db"
    driver.run_sweep(db, 2, diverging, workers=0, progress=False)
    rows = _db_rows(db)
    assert [r["status"] for r in rows] == ["failed", "failed"]
    assert all(r["error"].startswith("diverged at t = ") for r in rows)
    summary = sweep_report.summarize(rows)
    assert summary["successes"] == 0 and summary["failed_runs"] == 2


@pytest.mark.dask
def test_sweep_through_a_dask_scheduler_gives_the_local_rows(
    tmp_path, config, local_db, loopback_cluster
):
    db = tmp_path / "remote.db"
    done = driver.run_sweep(db, N, config, scheduler=loopback_cluster, progress=False)
    assert done.workers == 2 and done.ran == N
    assert [row_identity(r) for r in _db_rows(db)] == [row_identity(r) for r in _db_rows(local_db)]


def test_replay_writes_the_run_files_and_repeats_the_sample(tmp_path, local_db, capsys):
    out = tmp_path / "replay"
    assert main(["sweep", "replay", "--db", str(local_db), "--sample", "2", "--out", str(out)]) == 0
    assert "matches the stored row exactly" in capsys.readouterr().out
    assert (out / "runs" / "proposed_sample000002.npz").exists()
    assert (out / "scenario.yaml").exists() and any(out.glob("block_diagram.*"))
    stored = _db_rows(local_db)[2]
    row = json.loads((out / "metrics.json").read_text())[0]
    assert replay.replay_differences(stored, row) == []
    # the certified-box fields are part of the row, and the replay checks them
    assert isinstance(stored["metrics"]["in_certified_box"], bool)
    assert stored["metrics"]["box_usage"] == max(row["box_usage"].values())
    flipped = {
        **stored,
        "metrics": {**stored["metrics"], "in_certified_box": not row["in_certified_box"]},
    }
    assert replay.replay_differences(flipped, row) == [
        f"in_certified_box = {row['in_certified_box']!r} != stored {not row['in_certified_box']!r}"
    ]
    # The replayed scenario is an ordinary one: the sample's factors are its plant.
    plant = load_scenario(out / "scenario.yaml").plant
    assert {f: getattr(plant, f) for f in FACTORS} == stored["params"]["factors"]


def test_replay_of_a_sample_the_db_does_not_hold_is_an_error(tmp_path, local_db, capsys):
    """`--sample 999` of an N-sample DB: one line saying that it has no such sample, exit
    2, and nothing run or written (it used to run it and exit 0, "nothing to compare")."""
    out = tmp_path / "replay"
    argv = ["sweep", "replay", "--db", str(local_db), "--sample", "999", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"has no sample 999: its sweep has {N} samples, 0 to {N - 1}" in err
    assert not out.exists()


def test_fewer_samples_than_the_db_holds_are_reported_as_those(short_yaml, local_db, capsys):
    """`fjr sweep --samples 2` on an N-sample DB: the success of samples 0 and 1 (of 2),
    and that the DB holds N, not the N rows as if this command had run them."""
    successes = sum(not sweep_report.judge(r) for r in _db_rows(local_db) if r["sample_id"] < 2)
    argv = [
        "sweep", "--db", str(local_db), "--samples", "2", "--seed", str(SEED),
        "--level", str(LEVEL), "--scenario", str(short_yaml), "--workers", "0", "--no-progress",
    ]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert f"all 2 samples were already done (the DB holds {N}" in text
    assert f"success of samples 0 to 1: {100 * successes / 2:.1f} % ({successes}/2)" in text


def test_wilson_interval_known_values():
    assert sweep_report.wilson_interval(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-5)
    assert sweep_report.wilson_interval(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-5)
    assert sweep_report.wilson_interval(5, 10) == pytest.approx((0.23659, 0.76341), abs=1e-5)
    assert sweep_report.wilson_interval(190, 200) == pytest.approx((0.91042, 0.97262), abs=1e-5)


def test_report_and_curve_write_their_files(tmp_path, short_yaml, local_db, capsys):
    out = tmp_path / "report"
    assert main(["sweep", "report", "--db", str(local_db), "--out", str(out)]) == 0
    for name in ("metrics_hist.png", "metrics_vs_params.png"):
        assert (out / name).stat().st_size > 10_000
    text = (out / "summary.md").read_text()
    assert "95 % Wilson interval" in text and "## Worst samples" in text and "rms_error" in text
    summary = json.loads((out / "summary.json").read_text())
    rows = _db_rows(local_db)
    assert summary["samples"] == N
    assert summary["successes"] == sum(not sweep_report.judge(r) for r in rows)
    assert summary["quantiles"]["rms_error"]["q50"] > 0
    inside = sum(r["metrics"]["in_certified_box"] for r in rows if r["status"] == "ok")
    assert summary["certified_box"] == {
        "inside": inside,
        "outside": summary["ok_runs"] - inside,
        "unknown": 0,
    }
    assert f"stayed inside the box the design is certified on: {inside} of" in text

    curve = tmp_path / "curve"
    args = [
        "sweep",
        "curve",
        "--levels",
        "0.4,0.1",
        "--samples",
        "2",
        "--seed",
        "3",
        "--scenario",
        str(short_yaml),
        "--out",
        str(curve),
        "--workers",
        "0",
        "--no-progress",
    ]
    assert main(args) == 0
    assert "baseline" in capsys.readouterr().out
    assert (curve / "robustness_curve.png").stat().st_size > 10_000
    points = json.loads((curve / "curve.json").read_text())
    assert [(p["controller"], p["level"]) for p in points] == [
        ("proposed", 0.1),
        ("proposed", 0.4),
        ("baseline", 0.1),
        ("baseline", 0.4),
        ("improved", 0.1),
        ("improved", 0.4),
    ]
    assert all(p["samples"] == 2 for p in points)
    assert len(list(curve.glob("*.db"))) == 6 and (curve / "curve.md").exists()


def test_cli_parses_the_sweep_and_its_subcommands():
    parser = build_parser()
    args = parser.parse_args(["sweep", "--samples", "4", "--db", "x.db", "--level", "0.3"])
    assert (args.sweep_command, args.samples, args.level, args.controller) == (
        None,
        4,
        0.3,
        "proposed",
    )
    args = parser.parse_args(["sweep", "report", "--db", "x.db", "--out", "d"])
    assert args.sweep_command == "report" and args.func is sweep_cli.report
    args = parser.parse_args(["sweep", "curve", "--levels", "0.1,0.2", "--out", "d"])
    assert args.func is sweep_cli.curve and curve_samples(args) == 50
    with pytest.raises(ValueError, match="level"):
        sweep_curve.parse_levels("0.1,1.5")
    assert main(["sweep", "--samples", "2", "--db", "x.db", "--level", "1.2"]) == 2


def test_batched_engine_draws_the_same_plants_and_agrees(tmp_path, config, local_db):
    """Issue 6's fast sweep path: same parameters as RandomSimulation, metrics within tolerance."""
    batched = replace(config, engine="batched", block=3)
    db = tmp_path / "batched.db"
    driver.run_sweep(db, N, batched, workers=0, progress=False)
    fast = {r["sample_id"]: r for r in _db_rows(db)}
    for ref in _db_rows(local_db):
        row = fast[ref["sample_id"]]
        assert row["params"] == ref["params"]
        assert row["status"] == ref["status"] == "ok"
        for key in ("rms_error", "peak_error_disturbance", "final_error"):
            assert row["metrics"][key] == pytest.approx(ref["metrics"][key], rel=1e-4, abs=1e-6)
        assert row["metrics"]["oscillations"] == ref["metrics"]["oscillations"]


def test_batched_engine_rows_do_not_depend_on_n_or_chunks(tmp_path, config):
    batched = replace(config, engine="batched", block=3)
    small, large = tmp_path / "small.db", tmp_path / "large.db"
    driver.run_sweep(small, 2, batched, workers=0, progress=False)  # part of block 0
    driver.run_sweep(large, 5, batched, workers=0, progress=False)  # blocks 0 and 1
    a = {r["sample_id"]: row_identity(r) for r in _db_rows(small)}
    b = {r["sample_id"]: row_identity(r) for r in _db_rows(large)}
    assert set(a) == {0, 1} and set(b) == set(range(5))
    assert all(a[k] == b[k] for k in a)  # bit for bit


def test_batched_engine_is_part_of_therow_identity(tmp_path, config):
    db = tmp_path / "s.db"
    driver.run_sweep(db, 1, replace(config, engine="batched", block=3), workers=0, progress=False)
    with pytest.raises(ValueError, match="engine"):
        driver.run_sweep(db, 1, config, workers=0, progress=False)
    other_block = replace(config, engine="batched", block=4)
    with pytest.raises(ValueError, match="block"):
        driver.run_sweep(db, 1, other_block, workers=0, progress=False)


def test_options_before_the_curve_subcommand_are_kept():
    from fjr_drake.cli import build_parser

    args = build_parser().parse_args(["sweep", "--seed", "5", "curve", "--out", "d"])
    assert args.seed == 5 and args.sweep_command == "curve"
    args = build_parser().parse_args(["sweep", "curve", "--out", "d", "--seed", "3"])
    assert args.seed == 3
    args = build_parser().parse_args(["sweep", "--samples", "20", "curve", "--out", "d"])
    assert curve_samples(args) == 20
