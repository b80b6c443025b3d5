"""Sweeps on the stepped fused engine (issue 13): the default of a new `fjr sweep`."""

from __future__ import annotations

import json
import sqlite3
from dataclasses import replace

import pytest
from sweep_common import SHORT_YAML

from fjr_drake.cli import main
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.scenario.signals import DisturbanceSpec, TrajectorySpec
from fjr_drake.scenario.uncertainty import Uncertainty
from fjr_drake.studies.sweep import config as sweep_config
from fjr_drake.studies.sweep import driver, worker
from fjr_drake.studies.sweep import store as sweep_store
from fjr_drake.studies.sweep.store import SweepStore

SHORT = Scenario(
    name="short",
    t_end=0.3,
    trajectory=TrajectorySpec(qf=[0.3, 0.2], duration=0.1),
    disturbance=DisturbanceSpec(start=0.15, amplitude=20.0),
)
N, SEED, LEVEL = 5, 7, 0.3


def _config(engine: str, block: int | None = None) -> sweep_config.SweepConfig:
    return sweep_config.SweepConfig(
        SEED,
        "proposed",
        SHORT,
        Uncertainty.uniform(LEVEL),
        engine=engine,
        block=sweep_config.default_block(engine) if block is None else block,
    )


def _rows(db) -> dict[int, dict]:
    with SweepStore(db, create=False) as store:
        return {r["sample_id"]: r for r in store.rows()}


def _identity(row: dict) -> str:
    # `driver` says which driver stored the row (0: none, as `store.put` without one)
    return json.dumps(
        {k: v for k, v in row.items() if k not in ("wall_s", "driver")}, sort_keys=True
    )


@pytest.fixture(scope="module")
def drake_db(tmp_path_factory):
    db = tmp_path_factory.mktemp("drake") / "drake.db"
    driver.run_sweep(db, N, _config("drake"), workers=0, progress=False)
    return db


def test_fused_rows_are_the_drake_samples_within_tolerance(tmp_path, drake_db):
    db = tmp_path / "fused.db"
    done = driver.run_sweep(db, N, _config("fused"), workers=0, progress=False)
    assert (done.ran, done.failed) == (N, 0)
    fused, drake = _rows(db), _rows(drake_db)
    for k, ref in drake.items():
        row = fused[k]
        # the same RandomGenerator draws: the same seeds, factors and plants
        assert (row["seed"], row["params"]) == (ref["seed"], ref["params"])
        assert row["status"] == ref["status"] == "ok"
        for key in ("rms_error", "peak_error_disturbance", "final_error", "max_error_motion"):
            assert row["metrics"][key] == pytest.approx(ref["metrics"][key], rel=1e-4, abs=1e-6)
        assert row["metrics"]["oscillations"] == ref["metrics"]["oscillations"]


def test_fused_rows_depend_neither_on_block_nor_chunks_and_replay_exactly(tmp_path, capsys):
    a, b = tmp_path / "a.db", tmp_path / "b.db"
    driver.run_sweep(a, N, _config("fused", block=64), workers=0, progress=False)
    # blocks of 2, and the samples asked in another order and chunking
    rows = worker.run_chunk(_config("fused", block=2).to_json(), [4, 0, 2])
    rows += worker.run_chunk(_config("fused", block=2).to_json(), [3, 1])
    with SweepStore(b) as store:
        store.open_sweep(_config("fused", block=2), N)  # the block is no part of the identity
        store.put(rows)
    ra, rb = _rows(a), _rows(b)
    assert sorted(ra) == sorted(rb) == list(range(N))
    assert all(_identity(ra[k]) == _identity(rb[k]) for k in ra)  # bit for bit
    out = tmp_path / "replay"
    assert main(["sweep", "replay", "--db", str(a), "--sample", "3", "--out", str(out)]) == 0
    assert "matches the stored row exactly" in capsys.readouterr().out


def test_no_engine_flag_makes_fused_sweeps_and_resumes_older_dbs(tmp_path, drake_db, capsys):
    scenario = tmp_path / "short.yaml"
    scenario.write_text(SHORT_YAML)
    common = ["--seed", str(SEED), "--level", str(LEVEL), "--scenario", str(scenario)]
    common += ["--workers", "0", "--no-progress"]
    new = tmp_path / "new.db"
    assert main(["sweep", "--samples", "2", "--db", str(new), *common]) == 0
    with SweepStore(new, create=False) as store:
        assert store.config().engine == sweep_config.DEFAULT_ENGINE == "fused"
    # an older DB (engine drake, the default before): the same command resumes it
    old = tmp_path / "old.db"
    old.write_bytes(drake_db.read_bytes())
    capsys.readouterr()
    assert main(["sweep", "--samples", str(N + 1), "--db", str(old), *common]) == 0
    assert "1 samples run" in capsys.readouterr().out
    with SweepStore(old, create=False) as store:
        assert store.config().engine == "drake"
    # asking for another engine is refused, with the key that differs
    assert main(["sweep", "--samples", str(N), "--db", str(old), "--engine", "fused", *common]) == 2
    assert "engine is 'drake' in the DB but 'fused' here" in capsys.readouterr().err


def test_the_stepper_tolerances_are_part_of_a_fused_sweeps_identity(tmp_path):
    db = tmp_path / "s.db"
    driver.run_sweep(db, 1, _config("fused"), workers=0, progress=False)
    # a DB written with other tolerances (an older or newer version) is refused
    with sqlite3.connect(db) as conn:
        (text,) = conn.execute("SELECT value FROM config WHERE key = 'config_json'").fetchone()
        data = json.loads(text)
        assert data["stepper"] == _config("fused").stepper
        data["stepper"] = "bs3 rtol 0.001 atol 1e-06 h_init 0.0001"
        conn.execute("UPDATE config SET value = ? WHERE key = 'config_json'", (json.dumps(data),))
    with pytest.raises(ValueError, match="stepper"):
        driver.run_sweep(db, 2, _config("fused"), workers=0, progress=False)
    # the identity of the older engines has no such key (their DBs resume unchanged)
    assert "stepper" not in _config("drake").identity()
    assert "stepper" not in replace(_config("batched")).identity()


def test_a_db_made_with_another_stepper_resumes_and_replays_with_its_own(tmp_path, capsys):
    """A fused DB made before the paper's law's default integrator changed (bs3 1e-6, now
    bdf 1e-7): `fjr sweep` resumes it with the DB's integrator, and `fjr sweep replay`
    repeats its rows exactly (the sample's scenario carries it in `fused:`); a base
    scenario that names another integrator is refused, naming the key."""
    scenario = tmp_path / "short.yaml"
    scenario.write_text(SHORT_YAML)
    db = tmp_path / "older.db"
    older = replace(_config("fused"), stepper="bs3 rtol 1e-06 atol 1e-06 h_init 0.0001")
    assert older.stepper != _config("fused").stepper  # the default is another one now
    driver.run_sweep(db, 2, older, workers=0, progress=False)
    common = ["--seed", str(SEED), "--level", str(LEVEL), "--scenario", str(scenario)]
    common += ["--workers", "0", "--no-progress", "--db", str(db)]
    capsys.readouterr()
    assert main(["sweep", "--samples", "3", *common]) == 0
    assert "1 samples run" in capsys.readouterr().out
    rows = _rows(db)
    assert rows[2]["metrics"] == worker.run_chunk(older.to_json(), [2])[0]["metrics"]
    out = tmp_path / "replay"
    assert main(["sweep", "replay", "--db", str(db), "--sample", "2", "--out", str(out)]) == 0
    assert "matches the stored row exactly" in capsys.readouterr().out
    assert "method: bs3" in (out / "scenario.yaml").read_text()
    other = tmp_path / "bdf.yaml"
    other.write_text(SHORT_YAML + "fused:\n  method: bdf\n")
    common[common.index(str(scenario))] = str(other)
    assert main(["sweep", "--samples", "3", *common]) == 2
    assert "stepper is 'bs3 rtol 1e-06" in capsys.readouterr().err


def test_local_workers_are_forked_for_the_command_only():
    import sys

    import dask
    import distributed  # noqa: F401 (its defaults, as in a sweep)

    from fjr_drake.studies.sweep.local import forked_local_workers

    key = "distributed.worker.multiprocessing-method"
    before = dask.config.get(key, None)
    with forked_local_workers():
        assert dask.config.get(key) == ("fork" if sys.platform == "linux" else before)
    assert dask.config.get(key, None) == before
    assert dask.config.get("distributed.scheduler.allowed-failures") >= 0  # defaults kept


def test_a_realism_sweep_without_engine_flag_runs_through_drake(tmp_path):
    from fjr_drake.scenario.realism import RealismSpec

    realism = replace(SHORT, realism=RealismSpec(control_period=1e-3))
    assert sweep_store.resume_options(tmp_path / "new.db", scenario=realism)[0] == "drake"
    assert sweep_store.resume_options(tmp_path / "new.db", scenario=SHORT)[0] == "fused"
    assert sweep_store.resume_options(tmp_path / "new.db", "batched") == ("batched", 64)


def test_a_db_made_before_the_improved_law_resumes(tmp_path, capsys):
    """Issue 12 added an `improved:` section to every scenario; it changes no other
    controller's samples, so a DB whose stored scenario lacks it (made before) resumes."""
    import yaml

    scenario = tmp_path / "short.yaml"
    scenario.write_text(SHORT_YAML)
    db = tmp_path / "old.db"
    common = ["--seed", str(SEED), "--level", str(LEVEL), "--scenario", str(scenario)]
    common += ["--workers", "0", "--no-progress", "--db", str(db)]
    assert main(["sweep", "--samples", "1", *common]) == 0
    with sqlite3.connect(db) as conn:
        (text,) = conn.execute("SELECT value FROM config WHERE key = 'config_json'").fetchone()
        data = json.loads(text)
        stored = yaml.safe_load(data["scenario"])
        assert "improved" in stored
        del stored["improved"]
        data["scenario"] = yaml.safe_dump(stored)
        conn.execute("UPDATE config SET value = ? WHERE key = 'config_json'", (json.dumps(data),))
    capsys.readouterr()
    assert main(["sweep", "--samples", "2", *common]) == 0
    assert "1 samples run" in capsys.readouterr().out
    # for the improved law the section is part of the identity
    improved = tmp_path / "improved.db"
    args = ["sweep", "--samples", "1", "--controller", "improved", *common[:-1], str(improved)]
    assert main(args) == 0
    other = tmp_path / "other.yaml"
    other.write_text(SHORT_YAML + "improved:\n  rho: 3.0\n")
    args[args.index(str(scenario))] = str(other)
    assert main(args) == 2
    assert "improved.rho" in capsys.readouterr().err
