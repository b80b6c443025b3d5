"""Fault injection into sweeps: bad inputs, killed workers and drivers, drivers sharing a DB.

Every test here is marked `faults`; the fast ones run in the default suite, the
slow ones (real local clusters whose workers are killed at random, several
drivers as processes) also carry `slow`: run all of them with `-m faults`.
Each bounds its waits (a hang fails the test, it never blocks it) and checks,
after the fault and a resume: every sample present once, none of the healthy
samples stored as failed, and every row identical to an undisturbed run.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import random
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest
from sweep_common import (
    SHORT_YAML,
    dask_command,
    local_workers,
    row_identity,
    stop_processes,
)
from sweep_common import identities as _rows
from sweep_common import row_count as _count
from sweep_common import statuses as _statuses

from fjr_drake.cli import build_parser, main
from fjr_drake.cli import sweep as sweep_cli
from fjr_drake.errors import InputFileError
from fjr_drake.scenario.scenario import load_scenario
from fjr_drake.scenario.uncertainty import Uncertainty
from fjr_drake.studies.sweep import driver, replay, worker
from fjr_drake.studies.sweep import report as sweep_report
from fjr_drake.studies.sweep import store as sweep_store
from fjr_drake.studies.sweep.config import SweepConfig

pytestmark = pytest.mark.faults

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}

SEED, LEVEL = 11, 0.3


def _md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def config(short_yaml) -> SweepConfig:
    return SweepConfig(SEED, "proposed", load_scenario(short_yaml), Uncertainty.uniform(LEVEL))


class Reference:
    """Rows of the undisturbed sweep, computed in this process as they are asked for."""

    def __init__(self, config: SweepConfig):
        self.config, self.rows = config, {}

    def __call__(self, ids) -> dict[int, tuple]:
        missing = [k for k in ids if k not in self.rows]
        for row in worker.run_chunk(self.config.to_json(), missing):
            self.rows[row["sample_id"]] = row_identity(row)
        return {k: self.rows[k] for k in ids}


@pytest.fixture(scope="module")
def reference(config) -> Reference:
    return Reference(config)


def _assert_complete_and_identical(db, n: int, reference: Reference) -> None:
    rows = _rows(db)
    assert sorted(rows) == list(range(n)), "a sample is missing (ids are unique: primary key)"
    assert _statuses(db) == {"ok": n}, "a healthy sample is stored as failed or lost"
    assert rows == reference(range(n)), "a row differs from the undisturbed run"
    with sqlite3.connect(db, timeout=30) as conn:
        assert conn.execute("SELECT COUNT(*) FROM leases").fetchone()[0] == 0
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


#: The engine of the reference rows (`config`, `Reference`); a new DB's default is fused,
#: which also runs the short sweeps too fast for a kill to land in them.
DRAKE = ("--engine", "drake")


def _sweep_args(db, n, short_yaml, *extra) -> list[str]:
    return [
        "sweep",
        "--samples",
        str(n),
        "--db",
        str(db),
        "--seed",
        str(SEED),
        "--level",
        str(LEVEL),
        "--scenario",
        str(short_yaml),
        "--no-progress",
        *extra,
    ]


class Driver:
    """`fjr sweep ...` as a process of its own session (a kill reaches its workers too)."""

    def __init__(self, args: list[str], log: Path, env: dict | None = None):
        self.log = log
        self.out = open(log.with_suffix(".out"), "w")
        self.err = open(log.with_suffix(".err"), "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "fjr_drake.cli", *args],
            cwd=ROOT,
            env={**ENV, **(env or {})},
            stdout=self.out,
            stderr=self.err,
            start_new_session=True,
        )

    def workers(self) -> list[psutil.Process]:
        """The driver's local Dask worker processes (`sweep_common.local_workers`)."""
        return local_workers(self.proc.pid)

    def kill(self) -> None:
        """SIGKILL the driver and its workers, and reap it (no zombie)."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)

    def finish(self, timeout: float) -> tuple[int, str, str]:
        """Exit status, stdout, stderr; a driver still running after `timeout` s is a hang:
        it is killed and the test fails."""
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            self.close()
            pytest.fail(f"the sweep hung: still running after {timeout:g} s ({self.log})")
        self.close()
        return (
            self.proc.returncode,
            self.log.with_suffix(".out").read_text(),
            self.log.with_suffix(".err").read_text(),
        )

    def close(self) -> None:
        for f in (self.out, self.err):
            if not f.closed:
                f.close()


@pytest.fixture
def drivers():
    """Drivers started by a test; any still running at its end is killed."""
    started: list[Driver] = []
    yield started
    for d in started:
        if d.proc.poll() is None:
            d.kill()
        d.close()


def _ran(stdout: str) -> int:
    """Samples a driver says it ran (0 if all were done before it)."""
    m = re.search(r": (\d+) samples run", stdout)
    return int(m.group(1)) if m else 0


def _wait_for_rows(db, n: int, procs, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while _count(db) < n:
        for d in procs:
            assert d.proc.poll() is None, d.log.with_suffix(".err").read_text()[-3000:]
        assert time.monotonic() < deadline, f"fewer than {n} rows after {timeout:g} s"
        time.sleep(0.05)


# --------------------------------------------------------------------------- #
# Bad inputs: one line, exit 2, nothing written (fast)
# --------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def small_db(tmp_path_factory, config) -> Path:
    db = tmp_path_factory.mktemp("small") / "small.db"
    driver.run_sweep(db, 2, config, workers=0, progress=False)
    return db


def _one_line_error(capsys, command: str) -> str:
    captured = capsys.readouterr()
    err = captured.err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"fjr {command}: error: "), err
    return err


BAD_FILES = {
    "scenario_syntax": ("--scenario", "t_end: [1\n", r":2:1: YAML syntax error: expected"),
    "uncertainty_syntax": (
        "--uncertainty",
        "mass: !Uniform {min: 0.8, max: 1.2\n",
        r":2:1: YAML syntax error: expected ',' or '\}'",
    ),
    "uncertainty_empty": ("--uncertainty", "", r"the file is empty"),
    "gaussian_without_stddev": (
        "--uncertainty",
        "mass: !Gaussian {mean: 1.0}\n",
        r":1: uncertainty\.mass: !Gaussian is missing stddev",
    ),
    "uniform_without_min": (
        "--uncertainty",
        "mass: !Uniform {max: 3.0}\n",
        r":1: uncertainty\.mass: !Uniform is missing min",
    ),
    "disturbance_after_t_end": (
        "--scenario",
        "t_end: 1.0\n",
        r"stops at t_end = 1 s, but its disturbance ends at t = 2\.31 s: the targets",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_a_bad_input_file_is_one_line_and_writes_no_db(tmp_path, capsys, case):
    option, text, message = BAD_FILES[case]
    path = tmp_path / "input.yaml"
    path.write_text(text)
    db = tmp_path / "sweep.db"
    args = ["sweep", "--samples", "2", "--db", str(db), "--workers", "0", option, str(path)]
    assert main(args) == 2
    err = _one_line_error(capsys, "sweep")
    if case != "disturbance_after_t_end":
        assert str(path) in err
    assert re.search(message, err), err
    assert not db.exists()


def test_a_directory_given_as_a_file_says_so(tmp_path, capsys):
    for option in ("--scenario", "--uncertainty"):
        args = ["sweep", "--samples", "1", "--db", str(tmp_path / "s.db"), option, str(tmp_path)]
        assert main(args) == 2
        assert f"{tmp_path} is a directory, not a YAML file" in _one_line_error(capsys, "sweep")


def test_unusable_paths_are_one_line(tmp_path, capsys, short_yaml, small_db):
    afile = tmp_path / "afile"
    afile.write_text("not a directory\n")
    base = ["--seed", str(SEED), "--level", str(LEVEL), "--scenario", str(short_yaml)]
    assert main(["sweep", "--samples", "1", "--db", str(afile / "x.db"), *base]) == 2
    assert f"{afile} is a file, not a directory" in _one_line_error(capsys, "sweep")
    for args, command in (
        (["run", "--scenario", str(short_yaml), "--out", str(afile)], "run"),
        (["sweep", "replay", "--db", str(small_db), "--sample", "0", "--out", str(afile)], None),
        (["sweep", "report", "--db", str(small_db), "--out", str(afile)], None),
    ):
        command = command or " ".join(args[:2])
        assert main(args) == 2
        assert f"--out {afile} is a file, not a directory" in _one_line_error(capsys, command)
    assert main(["lmi", "--out", str(tmp_path)]) == 2
    assert "is a directory, not a file" in _one_line_error(capsys, "lmi")


def test_a_foreign_sqlite_file_is_refused_untouched(tmp_path, capsys, short_yaml):
    base = ["--seed", str(SEED), "--level", str(LEVEL), "--scenario", str(short_yaml)]
    for tables in (["samples (a)", "config (key, value)"], ["t (x)"]):
        db = tmp_path / f"foreign{len(tables)}.db"
        with sqlite3.connect(db) as conn:
            for table in tables:
                conn.execute(f"CREATE TABLE {table}")
        before = _md5(db)
        assert main(["sweep", "--samples", "1", "--db", str(db), "--workers", "0", *base]) == 2
        err = _one_line_error(capsys, "sweep")
        assert "is an SQLite file but not a sweep DB" in err and "left untouched" in err
        assert _md5(db) == before and sorted(p.name for p in tmp_path.glob(f"{db.name}*")) == [
            db.name
        ]
        assert main(["sweep", "report", "--db", str(db), "--out", str(tmp_path / "r")]) == 2
        assert "not a sweep DB" in _one_line_error(capsys, "sweep report")
        assert _md5(db) == before
    text = tmp_path / "text.db"
    text.write_text("no database\n")
    assert main(["sweep", "--samples", "1", "--db", str(text), "--workers", "0", *base]) == 2
    assert "is not a sweep DB (file is not a database)" in _one_line_error(capsys, "sweep")


def test_a_db_of_the_old_format_is_refused_with_what_to_do(tmp_path, capsys, short_yaml):
    db = tmp_path / "v1.db"
    with sqlite3.connect(db) as conn:  # the layout of sweep format 1
        conn.execute("CREATE TABLE config (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        conn.execute("CREATE TABLE samples (sample_id INTEGER PRIMARY KEY, status TEXT)")
        conn.execute("INSERT INTO config VALUES ('format', '1')")
    before = _md5(db)
    args = ["sweep", "--samples", "1", "--db", str(db), "--workers", "0"]
    assert main([*args, "--scenario", str(short_yaml)]) == 2
    err = _one_line_error(capsys, "sweep")
    assert "is a sweep DB of format 1; this fjr_drake reads format 2 only" in err
    assert "into a new --db" in err
    assert main(["sweep", "replay", "--db", str(db), "--sample", "0", "--out", str(tmp_path)]) == 2
    assert "format 1" in _one_line_error(capsys, "sweep replay")
    assert _md5(db) == before


def test_an_unreachable_scheduler_fails_at_once_and_writes_no_db(tmp_path, capsys, short_yaml):
    db = tmp_path / "s.db"
    start = time.monotonic()
    args = ["sweep", "--samples", "2", "--db", str(db), "--scheduler", "tcp://127.0.0.1:1"]
    assert main([*args, "--scenario", str(short_yaml)]) == 2
    assert time.monotonic() - start < driver.CONNECT_TIMEOUT_S
    err = _one_line_error(capsys, "sweep")
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:1: connection refused" in err
    assert not db.exists()
    assert main(["sweep", "--samples", "2", "--db", str(db), "--scheduler", "nonsense"]) == 2
    assert "is not a Dask address" in _one_line_error(capsys, "sweep")


def test_debug_shows_the_traceback(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("t_end: [1\n")
    with pytest.raises(InputFileError, match="YAML syntax error"):
        main(
            [
                "--debug",
                "sweep",
                "--samples",
                "1",
                "--db",
                str(tmp_path / "s"),
                "--scenario",
                str(path),
            ]
        )


def test_db_given_before_the_subcommand_is_kept(tmp_path, capsys, small_db):
    args = build_parser().parse_args(
        ["sweep", "--db", "x.db", "replay", "--sample", "1", "--out", "o"]
    )
    assert args.db == "x.db" and args.func is sweep_cli.replay
    args = build_parser().parse_args(["sweep", "report", "--db", "y.db", "--out", "o"])
    assert args.db == "y.db"
    out = tmp_path / "rp"
    assert main(["sweep", "--db", str(small_db), "replay", "--sample", "1", "--out", str(out)]) == 0
    assert "matches the stored row exactly" in capsys.readouterr().out
    assert main(["sweep", "--db", str(small_db), "report", "--out", str(tmp_path / "r")]) == 0
    assert main(["sweep", "replay", "--sample", "1", "--out", str(out)]) == 2
    assert "--db is required" in _one_line_error(capsys, "sweep replay")


def _read_only_mount_available() -> bool:
    return os.geteuid() == 0 and shutil.which("unshare") is not None


@pytest.mark.skipif(
    not _read_only_mount_available(), reason="needs root and unshare (a private ro bind mount)"
)
def test_a_db_in_a_read_only_directory_is_read_but_not_written(tmp_path, short_yaml, small_db):
    """The directory is made read-only by a bind mount in a private mount namespace (root
    ignores file modes); SQLite can then create no -shm file, so readers open it
    `immutable=1`."""
    ro = tmp_path / "ro"
    ro.mkdir()
    shutil.copy(small_db, ro / "s.db")
    code = f"""
import sys
from fjr_drake.cli import main
base = ["--seed", "{SEED}", "--level", "{LEVEL}", "--scenario", "{short_yaml}", "--no-progress"]
rcs = [
    main(["sweep", "report", "--db", "{ro}/s.db", "--out", "{tmp_path}/report"]),
    main(["sweep", "replay", "--db", "{ro}/s.db", "--sample", "1", "--out", "{tmp_path}/rp"]),
    main(["sweep", "--samples", "2", "--db", "{ro}/s.db", "--workers", "0", *base]),
    main(["sweep", "--samples", "3", "--db", "{ro}/s.db", "--workers", "0", *base]),
]
print("RCS", rcs)
"""
    script = (
        f"mount --bind {ro} {ro} && mount -o remount,ro,bind {ro} && {sys.executable} -c '{code}'"
    )
    proc = subprocess.run(
        ["unshare", "-m", "--propagation", "private", "sh", "-c", script],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert "RCS [0, 0, 0, 2]" in proc.stdout, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "matches the stored row exactly" in proc.stdout
    assert "all 2 samples were already done" in proc.stdout
    err = [line for line in proc.stderr.splitlines() if line.startswith("fjr ")]
    assert len(err) == 1 and "its directory" in err[0] and "is read-only" in err[0], proc.stderr
    assert "report` and `replay` can read it there" in err[0]
    assert sorted(p.name for p in ro.iterdir()) == ["s.db"]
    assert (tmp_path / "report" / "summary.md").exists()


# --------------------------------------------------------------------------- #
# The store: leases, lost rows, retries (fast)
# --------------------------------------------------------------------------- #


def _rows_for(config, ids, status="ok") -> list[dict]:
    rows = []
    for k in ids:
        row = worker.lost_row(config, k, "test")
        row["status"] = status
        rows.append(row)
    return rows


def test_drivers_claim_disjoint_samples_and_a_dead_drivers_are_taken_over(tmp_path, config):
    db = tmp_path / "leases.db"
    with sweep_store.SweepStore(db) as store:
        store.open_sweep(config, 10)
        a, b = store.register_driver(), store.register_driver()
        pending = list(range(10))
        assert store.claim(a, pending, 4) == ([0, 1, 2, 3], set())
        assert store.claim(b, pending, 4) == ([4, 5, 6, 7], set())
        store.put(_rows_for(config, [4, 5]), b)  # b finishes two, holds 6 and 7

        # b's process dies (here: the pid of a process that has exited and been reaped):
        # its leases go at once, on this host, to the next claim.
        gone = subprocess.Popen([sys.executable, "-c", "pass"])
        gone.wait()
        with sqlite3.connect(db) as conn:
            conn.execute("UPDATE drivers SET pid = ? WHERE driver_id = ?", (gone.pid, b))
        claimed, settled = store.claim(a, pending, 10)
        assert claimed == [6, 7, 8, 9] and settled == {4, 5}  # 0-3: a's own, in flight

        # On another host, only the heartbeat tells: a fresh one keeps the leases ...
        c = store.register_driver()
        with sqlite3.connect(db) as conn:
            conn.execute("UPDATE drivers SET host = 'elsewhere' WHERE driver_id = ?", (a,))
        assert store.claim(c, [0, 1], 2) == ([], set())
        # ... one older than the lease lets them go.
        with sqlite3.connect(db) as conn:
            conn.execute(
                "UPDATE drivers SET heartbeat = ? WHERE driver_id = ?",
                (time.time() - sweep_store.LEASE_TIMEOUT_S - 1, a),
            )
        assert store.claim(c, [0, 1], 2) == ([0, 1], set())


def test_a_result_is_never_overwritten_and_lost_rows_are_run_again(tmp_path, config):
    db = tmp_path / "put.db"
    with sweep_store.SweepStore(db) as store:
        store.open_sweep(config, 4)
        me = store.register_driver()
        store.put(_rows_for(config, [0]), me)
        store.put(_rows_for(config, [1], "lost"), me)
        store.put(_rows_for(config, [2], "failed"), me)
        # A second row for 0 (another driver that ran it too) is dropped; lost -> ok replaces.
        assert store.put(_rows_for(config, [0, 1], "failed"), me + 1) == _rows_for(
            config, [1], "failed"
        )
        assert store.put(_rows_for(config, [2], "lost"), me) == []  # lost never hides a result
        assert store.done_ids() == {0, 1, 2}
        # --retry-failed: a failed row stored by another driver may be replaced ...
        assert len(store.put(_rows_for(config, [2]), me + 2, frozenset({2}))) == 1
        assert store.ids_with_status("ok") == {0, 2}


def test_lost_samples_are_no_results_and_a_resume_runs_them(
    tmp_path, config, reference, capsys, short_yaml
):
    db = tmp_path / "lost.db"
    driver.run_sweep(db, 4, config, workers=0, progress=False)
    with sqlite3.connect(db) as conn:  # as if their workers had kept dying under them
        conn.execute("UPDATE samples SET status = 'lost' WHERE sample_id IN (1, 3)")
    summary = sweep_report.summarize(list(_rows_for_db(db).values()))
    assert summary["samples"] == 2 and summary["lost"] == 2 and summary["failed_runs"] == 0
    args = _sweep_args(db, 4, short_yaml, "--workers", "0")
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "2 samples run (0 failed runs)" in out and "2 were already done" in out
    _assert_complete_and_identical(db, 4, reference)


def test_retry_failed_runs_the_failed_samples_again(tmp_path, capsys):
    db, scenario = tmp_path / "failed.db", tmp_path / "tight.yaml"
    scenario.write_text(SHORT_YAML + "divergence_bound: 0.2\n")  # the motion to 0.3 rad "diverges"
    args = _sweep_args(db, 2, scenario, "--workers", "0")
    assert main(args) == 0
    assert "2 samples run (2 failed runs)" in capsys.readouterr().out
    with sqlite3.connect(db) as conn:
        first = dict(conn.execute("SELECT sample_id, driver FROM samples"))
    assert main(args) == 0
    assert "all 2 samples were already done" in capsys.readouterr().out
    assert main([*args, "--retry-failed"]) == 0
    assert "2 samples run (2 failed runs)" in capsys.readouterr().out
    with sqlite3.connect(db) as conn:
        second = dict(conn.execute("SELECT sample_id, driver FROM samples"))
    assert set(second) == {0, 1} and all(second[k] != first[k] for k in second)


def test_replay_of_a_batched_sample_uses_the_batched_tolerance(tmp_path, short_yaml, capsys):
    db = tmp_path / "batched.db"
    args = _sweep_args(db, 3, short_yaml, "--workers", "0", "--engine", "batched", "--block", "3")
    assert main(args) == 0
    out = tmp_path / "replay"
    assert main(["sweep", "replay", "--db", str(db), "--sample", "2", "--out", str(out)]) == 0
    assert "matches the stored row within the batched engine's tolerance" in capsys.readouterr().out
    stored = _rows_for_db(db)[2]
    row = json.loads((out / "metrics.json").read_text())[0]
    assert replay.replay_differences(stored, row, "batched") == []
    stored["metrics"]["rms_error"] += 1e-4  # far beyond the engine's accuracy
    assert replay.replay_differences(stored, row, "batched")[0].startswith("rms_error = ")
    assert replay.replay_differences(_rows_for_db(db)[2], row, "drake")  # not bit for bit


def _rows_for_db(db) -> dict[int, dict]:
    with sweep_store.SweepStore(db, create=False) as store:
        return {r["sample_id"]: r for r in store.rows()}


# --------------------------------------------------------------------------- #
# Real faults (fast): two drivers share a DB; a worker killed under a sample
# --------------------------------------------------------------------------- #


def _run_drivers(tmp_path, short_yaml, drivers, n_drivers: int, n: int, *extra) -> list:
    db = tmp_path / "shared.db"
    for i in range(n_drivers):
        drivers.append(Driver(_sweep_args(db, n, short_yaml, *extra), tmp_path / f"driver{i}.log"))
    results = [d.finish(timeout=120 + 30 * n_drivers) for d in drivers]
    for rc, _, err in results:
        assert rc == 0, err[-3000:]
    return db, results


def test_two_drivers_on_one_db_share_the_work(tmp_path, short_yaml, drivers, reference):
    n = 12
    # the reference rows are the drake engine's (`config`); a new DB's default is fused
    db, results = _run_drivers(tmp_path, short_yaml, drivers, 2, n, "--workers", "0", *DRAKE)
    ran = [_ran(out) for _, out, _ in results]
    assert sum(ran) == n, f"samples run twice (or not at all): {ran}"
    _assert_complete_and_identical(db, n, reference)
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*) FROM drivers").fetchone()[0] == 0


def _local_worker_pids(client) -> list[int]:
    return sorted(client.run(os.getpid).values())


def test_a_worker_killed_under_a_sample_makes_it_lost_not_failed(
    tmp_path, config, reference, monkeypatch
):
    """With `allowed-failures` 0 Dask gives up on a task at the first death of its worker,
    and with LOST_AFTER 1 the driver at once: the sample is stored `lost` (no result), the
    command says to re-run, and the re-run completes it with the undisturbed row."""
    import dask

    monkeypatch.setattr(driver, "LOST_AFTER", 1)
    db, n = tmp_path / "lost.db", 10
    with (
        dask.config.set({"distributed.scheduler.allowed-failures": 0}),
        driver.dask_client(workers=2) as client,
    ):
        pids = _local_worker_pids(client)

        def kill_one():
            deadline = time.monotonic() + 60
            while _count(db) < 2 and time.monotonic() < deadline:
                time.sleep(0.02)
            os.kill(pids[0], signal.SIGKILL)

        killer = threading.Thread(target=kill_one, daemon=True)
        killer.start()
        done = driver.run_sweep(db, n, config, client=client, chunk_size=1, progress=False)
        killer.join(timeout=60)
    assert done.lost >= 1 and done.failed == 0 and done.ran + done.lost == n
    statuses = _statuses(db)
    assert statuses.get("failed", 0) == 0 and statuses["lost"] == done.lost
    lost = [r for r in _rows_for_db(db).values() if r["status"] == "lost"]
    assert all("re-run the sweep" in r["error"] for r in lost)
    again = driver.run_sweep(db, n, config, workers=0, progress=False)
    assert again.ran == done.lost and again.skipped == n - done.lost
    _assert_complete_and_identical(db, n, reference)


# --------------------------------------------------------------------------- #
# Real faults (slow, opt-in): workers killed at random, the cluster emptied twice,
# two and four drivers, a driver killed while another runs, a remote cluster that
# loses its only worker
# --------------------------------------------------------------------------- #


def _kill(processes) -> int:
    killed = 0
    for proc in processes:
        try:
            proc.send_signal(signal.SIGKILL)
            killed += 1
        except psutil.Error:
            pass
    return killed


def _resume(args, log: Path, drivers) -> str:
    """Run the same command again, undisturbed; it must complete. Returns its stdout."""
    again = Driver(args, log)
    drivers.append(again)
    rc, out, err = again.finish(timeout=300)
    assert rc == 0, err[-3000:]
    return out


@pytest.mark.slow
def test_workers_killed_at_random_times(tmp_path, short_yaml, drivers, reference):
    # long enough for several kills: the forked workers run ~4 samples/s each (measured)
    n, db = 300, tmp_path / "random.db"
    args = _sweep_args(db, n, short_yaml, "--workers", "2", "--worker-timeout", "60", *DRAKE)
    d = Driver(args, tmp_path / "driver.log")
    drivers.append(d)
    _wait_for_rows(db, 1, [d], timeout=120)
    rng, kills = random.Random(15), 0
    deadline = time.monotonic() + 120
    while d.proc.poll() is None and time.monotonic() < deadline and kills < 10:
        time.sleep(rng.uniform(1.0, 4.0))
        workers = d.workers()
        if workers:
            kills += _kill(rng.sample(workers, rng.randint(1, len(workers))))
    rc, _, err = d.finish(timeout=300)
    assert kills >= 3, f"the sweep ended after {kills} kills"
    assert _statuses(db).get("failed", 0) == 0, "a worker's death was stored as a result"
    if rc == 2:  # samples whose workers died under them too often: lost, never failed
        assert "samples were lost" in err and "Re-run the same command" in err, err
        _resume(args, tmp_path / "resume.log", drivers)
    else:
        assert rc == 0, err[-3000:]
    _assert_complete_and_identical(db, n, reference)


@pytest.mark.slow
def test_both_workers_killed_twice_15_s_apart(tmp_path, short_yaml, drivers, reference):
    """The case that used to hang: Dask's SpecCluster forgets a worker that is not back
    within `distributed.deploy.lost-worker-timeout` (15 s) and never replaces it, so a
    second kill at about that time left no worker, and the driver waited forever. Here the
    timeout is 1 s, so that every restart (pydrake's import alone takes longer) is
    forgotten: the driver must scale the cluster back up, twice."""
    # past the 15 s wait and two restarts at ~4 samples/s per forked worker (measured)
    n, db = 400, tmp_path / "twice.db"
    args = _sweep_args(db, n, short_yaml, "--workers", "2", "--worker-timeout", "90", *DRAKE)
    d = Driver(
        args, tmp_path / "driver.log", env={"DASK_DISTRIBUTED__DEPLOY__LOST_WORKER_TIMEOUT": "1s"}
    )
    drivers.append(d)
    _wait_for_rows(db, 2, [d], timeout=120)
    first = d.workers()
    assert len(first) == 2 and _kill(first) == 2
    time.sleep(15)
    assert d.proc.poll() is None, "the sweep ended before the second kill"
    second = d.workers()
    assert second and {p.pid for p in second}.isdisjoint(p.pid for p in first)
    _kill(second)
    rc, out, err = d.finish(timeout=300)
    assert rc == 0, err[-3000:]
    assert "on 2 workers" in out
    _assert_complete_and_identical(db, n, reference)


@pytest.mark.slow
@pytest.mark.parametrize("n_drivers", [2, 4])
def test_drivers_on_one_db_share_the_work(tmp_path, short_yaml, drivers, reference, n_drivers):
    n = 40
    db, results = _run_drivers(
        tmp_path, short_yaml, drivers, n_drivers, n, "--workers", "1", "--chunk-size", "2", *DRAKE
    )
    ran = [_ran(out) for _, out, _ in results]
    assert sum(ran) == n, f"samples run twice (or not at all): {ran}"
    assert sum(r > 0 for r in ran) >= 2, f"one driver did all the work: {ran}"
    _assert_complete_and_identical(db, n, reference)


@pytest.mark.slow
def test_a_driver_killed_while_another_runs(tmp_path, short_yaml, drivers, reference):
    """The survivor takes over the killed driver's leased samples at once (its pid is gone on
    this host), not after the lease timeout, and completes the sweep."""
    n, db = 30, tmp_path / "killed.db"
    args = _sweep_args(db, n, short_yaml, "--workers", "0", *DRAKE)
    a = Driver(args, tmp_path / "a.log")
    drivers.append(a)
    _wait_for_rows(db, 1, [a], timeout=120)
    b = Driver(args, tmp_path / "b.log")
    drivers.append(b)
    _wait_for_rows(db, 6, [a, b], timeout=120)
    a.kill()
    killed_at = time.monotonic()
    rc, out, err = b.finish(timeout=240)
    assert rc == 0, err[-3000:]
    assert time.monotonic() - killed_at < sweep_store.LEASE_TIMEOUT_S
    assert _ran(out) > 0
    _assert_complete_and_identical(db, n, reference)
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*) FROM drivers").fetchone()[0] == 0


class Loopback:
    """A `dask scheduler` and `dask worker` processes on 127.0.0.1, each in its own session
    (killing a worker's group is a preempted node: nanny and worker gone)."""

    def __init__(self, tmp_path: Path):
        self.tmp_path, self.procs = tmp_path, []
        info = tmp_path / "scheduler.json"
        self.scheduler = self._start(
            "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
            "--scheduler-file", str(info),
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while not (info.exists() and info.read_text().strip()):
            assert time.monotonic() < deadline, "dask scheduler did not start"
            time.sleep(0.1)
        self.address = json.loads(info.read_text())["address"]

    def _start(self, *args) -> subprocess.Popen:
        log = open(self.tmp_path / f"dask{len(self.procs)}.log", "w")
        proc = subprocess.Popen(
            dask_command(*args), stdout=log, stderr=log, env=ENV, start_new_session=True
        )
        self.procs.append((proc, log))
        return proc

    def worker(self) -> subprocess.Popen:
        from distributed import Client

        proc = self._start(
            "worker", self.address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"
        )
        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(len(client.nthreads()) + 1, timeout=90)
        return proc

    def close(self) -> None:
        stop_processes(self.procs)


@pytest.mark.slow
@pytest.mark.dask
def test_a_remote_cluster_that_loses_its_workers_ends_with_an_error(
    tmp_path, short_yaml, drivers, reference
):
    """A remote cluster cannot be restored from here: after --worker-timeout without any
    worker the driver exits with one line, the finished rows kept; a resume with a new
    worker completes the sweep."""
    cluster = Loopback(tmp_path)
    try:
        node = cluster.worker()
        n, db = 60, tmp_path / "remote.db"
        args = _sweep_args(db, n, short_yaml, "--scheduler", cluster.address, *DRAKE)
        d = Driver([*args, "--worker-timeout", "10"], tmp_path / "driver.log")
        drivers.append(d)
        _wait_for_rows(db, 3, [d], timeout=120)
        os.killpg(node.pid, signal.SIGKILL)  # a preempted node: nanny and worker gone
        node.wait(timeout=30)
        before = _count(db)
        rc, _, err = d.finish(timeout=120)
        assert rc == 2
        lines = err.strip().splitlines()
        assert lines[-1].startswith("fjr sweep: error: the Dask cluster at "), err[-2000:]
        assert "has had no worker for 10 s" in lines[-1] and "re-run the command" in lines[-1]
        assert _count(db) >= before and _statuses(db).get("failed", 0) == 0
        cluster.worker()
        _resume(args, tmp_path / "resume.log", drivers)
        _assert_complete_and_identical(db, n, reference)
    finally:
        cluster.close()


# --------------------------------------------------------------------------- #
# Faults of the machine on the default (fused) engine: environment faults are no results,
# a bad cache heals, every wait is bounded (issue 21)
# --------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def fused_config(short_yaml) -> SweepConfig:
    """The configuration `fjr sweep` makes for a new DB with `_sweep_args` (fused engine)."""
    from fjr_drake.studies.sweep.config import DEFAULT_ENGINE, default_block

    assert DEFAULT_ENGINE == "fused"
    scenario, uncertainty = load_scenario(short_yaml), Uncertainty.uniform(LEVEL)
    return SweepConfig(
        SEED, "proposed", scenario, uncertainty, engine="fused", block=default_block("fused")
    )


@pytest.fixture(scope="module")
def fused_reference(fused_config) -> Reference:
    return Reference(fused_config)


def _no_compiler_env(tmp_path: Path) -> dict:
    """A PATH with this interpreter and no C compiler, CC pointing nowhere, a fresh cache."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    if not (bin_dir / "python").exists():
        (bin_dir / "python").symlink_to(sys.executable)
    return {
        "PATH": str(bin_dir),
        "CC": str(tmp_path / "no-cc"),
        "FJR_CACHE_DIR": str(tmp_path / "c"),
    }


def test_no_compiler_stops_the_sweep_with_one_line_and_the_rerun_runs_it(
    tmp_path, short_yaml, drivers, fused_reference
):
    n, db = 20, tmp_path / "nocc.db"
    args = _sweep_args(db, n, short_yaml, "--workers", "2")
    d = Driver(args, tmp_path / "nocc.log", env=_no_compiler_env(tmp_path))
    drivers.append(d)
    rc, _, err = d.finish(timeout=120)
    assert rc == 2 and err.count("\n") == 1, err
    assert "no C compiler found (set CC, or install gcc), needed by the fused sweep engine" in err
    assert "--engine drake" in err and not db.exists()  # refused before a DB was made
    out = _resume(args, tmp_path / "fixed.log", drivers)  # the compiler is back
    assert f"{n} samples run" in out
    _assert_complete_and_identical(db, n, fused_reference)


def test_a_worker_that_cannot_compile_stores_nothing_failed(
    tmp_path, fused_config, fused_reference
):
    """A worker (e.g. a remote machine) without a compiler: the sweep stops with one line,
    no row is `failed`, and the rerun on a healthy worker runs every sample."""
    from fjr_drake.codegen import stepper
    from fjr_drake.errors import EnvironmentFault

    db, n = tmp_path / "worker.db", 12
    fresh = str(tmp_path / "worker-cache")

    def break_compiler():
        os.environ.update(CC="/nonexistent/cc", PATH="/nonexistent", FJR_CACHE_DIR=fresh)
        stepper._CACHE.clear()

    def mend(path):
        os.environ.update(PATH=path)
        os.environ.pop("CC", None)

    with driver.dask_client(workers=1) as client:
        client.run(break_compiler)
        with pytest.raises(EnvironmentFault, match=r"the sweep stopped.*no C compiler found"):
            driver.run_sweep(db, n, fused_config, client=client, progress=False)
        assert _statuses(db).get("failed", 0) == 0 and _count(db) == 0
        client.run(mend, os.environ["PATH"])
        done = driver.run_sweep(db, n, fused_config, client=client, progress=False)
    assert done.ran == n
    _assert_complete_and_identical(db, n, fused_reference)


def test_a_truncated_library_in_the_cache_is_rebuilt_by_the_sweep(
    tmp_path, short_yaml, drivers, fused_reference
):
    """The issue's case: the stepper cut to half crashed `fjr run` (SIGBUS) and hung a sweep."""
    cache = tmp_path / "cache"
    env = {"FJR_CACHE_DIR": str(cache)}
    first = Driver(
        _sweep_args(tmp_path / "a.db", 2, short_yaml, "--workers", "0"), tmp_path / "a.log", env
    )
    drivers.append(first)
    assert first.finish(timeout=120)[0] == 0
    (lib,) = cache.glob("fjr_stepper_*.so")
    lib.write_bytes(lib.read_bytes()[: lib.stat().st_size // 2])
    n, db = 40, tmp_path / "b.db"
    d = Driver(_sweep_args(db, n, short_yaml, "--workers", "2"), tmp_path / "b.log", env)
    drivers.append(d)
    rc, _, err = d.finish(timeout=120)
    assert rc == 0, err
    notices = [line for line in err.splitlines() if "fjr_drake: cache:" in line]
    assert len(notices) == 1 and "cut short" in notices[0] and "making it again" in notices[0]
    _assert_complete_and_identical(db, n, fused_reference)


def test_a_batch_halted_by_its_budget_stores_nothing(tmp_path, capsys):
    scenario = tmp_path / "slow.yaml"
    scenario.write_text(SHORT_YAML + "max_wall_s: 1.0e-6\n")  # spent before the first step
    db = tmp_path / "budget.db"
    assert main(_sweep_args(db, 4, scenario, "--workers", "0")) == 2
    err = _one_line_error(capsys, "sweep")
    assert "was halted: wall-clock budget of" in err and "No row was stored" in err
    assert _count(db) == 0


def test_a_batch_halted_once_runs_on_the_rerun(
    tmp_path, capsys, short_yaml, monkeypatch, fused_reference
):
    """A budget halt of a loaded moment: the sweep stops storing nothing, and the same
    command run again (the machine idle again) stores the undisturbed rows."""
    real, halted = worker.simulate_batch, []

    def halted_once(*args, **kwargs):
        batch = real(*args, **kwargs)
        if not halted:
            halted.append(True)
            batch.stopped = "wall-clock budget of 9.6 s spent"
        return batch

    monkeypatch.setattr(worker, "simulate_batch", halted_once)
    db, n = tmp_path / "halted.db", 40
    args = _sweep_args(db, n, short_yaml, "--workers", "0")
    assert main(args) == 2
    assert "was halted: wall-clock budget of 9.6 s spent" in _one_line_error(capsys, "sweep")
    assert _count(db) == 0
    assert main(args) == 0
    _assert_complete_and_identical(db, n, fused_reference)


def test_a_memory_error_is_no_result(tmp_path, capsys, short_yaml, monkeypatch):
    def out_of_memory(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(worker, "simulate_batch", out_of_memory)
    db = tmp_path / "oom.db"
    assert main(_sweep_args(db, 3, short_yaml, "--workers", "0")) == 2
    assert "the machine cannot run its samples: out of memory" in _one_line_error(capsys, "sweep")
    assert _count(db) == 0


def test_a_lock_held_by_a_stopped_process_is_waited_out_then_named(
    tmp_path, fused_config, monkeypatch, capsys
):
    """A driver stopped (SIGSTOP) while it holds SQLite's write lock: the next write waits a
    bounded time, says which process holds the lock, then ends with one line naming it."""
    db = tmp_path / "locked.db"
    driver.run_sweep(db, 1, fused_config, workers=0, progress=False)
    holder = subprocess.Popen(
        [sys.executable, "-c", (
            "import os, signal, sqlite3, sys\n"
            f"c = sqlite3.connect({str(db)!r}, isolation_level=None)\n"
            "c.execute('BEGIN IMMEDIATE')\n"
            "print('locked', flush=True)\n"
            "os.kill(os.getpid(), signal.SIGSTOP)\n"
        )],
        stdout=subprocess.PIPE,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == b"locked"
        monkeypatch.setattr(sweep_store, "LOCK_POLL_S", 0.5)
        monkeypatch.setattr(sweep_store, "LOCK_WAIT_S", 3.0)
        start = time.monotonic()
        with pytest.raises(sweep_store.SweepStoreError) as err:
            driver.run_sweep(db, 3, fused_config, workers=0, progress=False)
        assert time.monotonic() - start < 30
        message = str(err.value)
        assert "locked for" in message and f"process {holder.pid} (" in message
        assert ", stopped)" in message and "kill -CONT" in message
        notice = capsys.readouterr().err  # one line, though the holder's -c script has several
        assert f"held by process {holder.pid}" in notice and notice.count("\n") == 1, notice
        assert "\0" not in notice and f"({sys.executable} -c import os," in notice, notice
    finally:
        holder.kill()
        holder.wait(timeout=30)
        holder.stdout.close()
    done = driver.run_sweep(db, 3, fused_config, workers=0, progress=False)
    assert done.ran == 2


def test_the_db_removed_mid_sweep_stops_the_driver(tmp_path, fused_config):
    folder = tmp_path / "gone"
    folder.mkdir()
    db = folder / "s.db"

    def remove():
        deadline = time.monotonic() + 60
        while _count(db) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        shutil.rmtree(folder)

    thread = threading.Thread(target=remove, daemon=True)
    thread.start()
    with pytest.raises(
        sweep_store.SweepStoreError, match=r"was removed or replaced while the sweep"
    ):
        driver.run_sweep(db, 5000, fused_config, workers=0, progress=False)
    thread.join(timeout=60)


def test_leases_of_a_driver_without_progress_are_taken_over(
    tmp_path, fused_config, fused_reference
):
    """A peer that is alive (fresh heartbeat, its process exists) but commits nothing: once
    its reported patience is spent its leased samples are run by another driver, well
    before its lease would lapse (LEASE_TIMEOUT_S)."""
    n, db = 8, tmp_path / "stalled.db"
    driver.run_sweep(db, 1, fused_config, workers=0, progress=False)
    with sweep_store.SweepStore(db) as store:
        stalled = store.register_driver()  # this process: alive, heartbeat fresh
        claimed, _ = store.claim(stalled, list(range(1, n)), n)
        assert claimed == list(range(1, n))
        store.report_progress(stalled, 0.5)
    time.sleep(1.0)
    start = time.monotonic()
    done = driver.run_sweep(db, n, fused_config, workers=0, progress=False)
    assert time.monotonic() - start < sweep_store.LEASE_TIMEOUT_S / 2
    assert done.ran == n - 1
    rows = _rows(db)
    assert rows == fused_reference(range(n))


@pytest.mark.slow
def test_a_stopped_worker_does_not_stall_the_fused_sweep(tmp_path, drivers, fused_config):
    """The issue's case: one local worker stopped (SIGSTOP) mid-sweep and left stopped stalled
    the sweep ~10 min (Dask's worker TTL). Now its heartbeat lapses in LOCAL_WORKER_TTL_S,
    its tasks run elsewhere, and the rows are those of an undisturbed run."""
    n, db = 2000, tmp_path / "stopped.db"
    scenario = tmp_path / "full.yaml"
    scenario.write_text("name: full\n")  # the default 4 s run: 26 to 35 ms a sample (measured)
    args = _sweep_args(db, n, scenario, "--workers", "2")
    d = Driver(args, tmp_path / "driver.log")
    drivers.append(d)
    _wait_for_rows(db, 100, [d], timeout=120)
    (victim, *_) = d.workers()
    victim.suspend()
    start = time.monotonic()
    try:
        rc, _, err = d.finish(timeout=300)
    finally:
        with contextlib.suppress(psutil.Error):
            victim.kill()
    assert rc == 0, err[-3000:]
    assert time.monotonic() - start < 120
    assert _count(db) == n and "lost" not in _statuses(db)
    undisturbed = tmp_path / "undisturbed.db"
    calm = Driver(_sweep_args(undisturbed, n, scenario, "--workers", "2"), tmp_path / "calm.log")
    drivers.append(calm)
    assert calm.finish(timeout=300)[0] == 0
    assert _rows(db) == _rows(undisturbed)


@pytest.mark.slow
def test_fused_workers_killed_at_random_times(tmp_path, drivers):
    n, db = 3000, tmp_path / "killed.db"
    scenario = tmp_path / "full.yaml"
    scenario.write_text("name: full\n")
    args = _sweep_args(db, n, scenario, "--workers", "2", "--worker-timeout", "60")
    d = Driver(args, tmp_path / "driver.log")
    drivers.append(d)
    _wait_for_rows(db, 50, [d], timeout=120)
    rng, kills = random.Random(21), 0
    while d.proc.poll() is None and kills < 4:
        time.sleep(rng.uniform(0.5, 2.0))
        workers = d.workers()
        if workers:
            kills += _kill(rng.sample(workers, 1))
    rc, _, err = d.finish(timeout=300)
    assert kills >= 2, f"the sweep ended after {kills} kills"
    if rc == 2:
        assert "samples were lost" in err, err
        _resume(args, tmp_path / "resume.log", drivers)
    else:
        assert rc == 0, err[-3000:]
    undisturbed = tmp_path / "undisturbed.db"
    calm = Driver(_sweep_args(undisturbed, n, scenario, "--workers", "2"), tmp_path / "calm.log")
    drivers.append(calm)
    assert calm.finish(timeout=300)[0] == 0
    assert _rows(db) == _rows(undisturbed) and len(_rows(db)) == n


def _hang_first_task(seconds: float) -> None:
    """On a worker: its first task sleeps `seconds` before it runs (a hung worker)."""
    from fjr_drake.studies.sweep import worker as module

    real = module.run_chunk
    hung = []

    def run_chunk(config_json, ids):
        if not hung:
            hung.append(True)
            time.sleep(seconds)
        return real(config_json, ids)

    module.run_chunk = run_chunk


def test_a_task_past_its_deadline_is_cancelled_and_resubmitted(
    tmp_path, fused_config, fused_reference, monkeypatch, capsys
):
    """A worker that hangs in its first task: past the task's deadline (here 4 s: no cost
    measured yet, max_wall_s 0.05 s a sample) the driver says so, cancels the task, restarts
    that worker and submits the task again; every row is the undisturbed one."""
    from dataclasses import replace

    config = replace(fused_config, scenario=replace(fused_config.scenario, max_wall_s=0.05))
    monkeypatch.setattr(driver, "DEADLINE_FACTOR", 1.0)
    monkeypatch.setattr(driver, "DEADLINE_SLACK_S", 4.0)
    db, n = tmp_path / "deadline.db", 6
    with driver.dask_client(workers=2) as client:
        hung = sorted(client.nthreads())[0]
        client.run(_hang_first_task, 600.0, workers=[hung])  # until it is restarted
        start = time.monotonic()
        done = driver.run_sweep(db, n, config, client=client, chunk_size=1, progress=False)
    assert time.monotonic() - start < 60
    err = capsys.readouterr().err
    assert "past its deadline of 4 s (a stopped or hung worker?): cancelled, submitted again" in err
    assert f"its worker {hung} restarted" in err
    assert done.ran == n and done.lost == 0
    reference = Reference(config)
    assert _rows(db) == reference(range(n))
