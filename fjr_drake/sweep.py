"""Monte Carlo robustness sweeps through Drake: sampling, Dask execution, SQLite store.

A sweep runs one controller on N plants drawn from an `Uncertainty` model.
The controllers keep the nominal model; only the true plant is sampled.

Sampling (through Drake):

- Sample k has its own seed, `sample_seed(seed, k)`: the first 32-bit word of
  numpy's `SeedSequence(seed, spawn_key=(k,))`, i.e. of the k-th child of
  `SeedSequence(seed).spawn(...)`. It depends on (seed, k) only, so neither N,
  nor the chunking, nor the number of workers changes a sample.
- The sample runs through Drake's `RandomSimulation` with
  `RandomGenerator(seed_k)`. The plant's randomness lives in the simulator
  factory that `RandomSimulation` calls with that generator: the factory
  draws the factors (`Uncertainty.sample`) and builds the closed loop with
  `diagram.make_simulator(..., params=...)`. Every other initial value is a
  system default, so the `SetRandomContext` that follows leaves it unchanged.
  (`MonteCarloSimulation` is not used: it feeds one generator through all
  its samples, so sample k would depend on samples 0..k-1 and a worker could
  not start a chunk at k.)
- The output callback reads the loggers from the context at the final time
  (or where the divergence monitor stopped the run) and evaluates the metrics
  with `experiment.evaluate`. A run that diverges, or raises, is a row with
  status 'failed' and the reason; the sweep goes on.

Execution: `run_chunk(config_json, sample_ids) -> rows` is the unit of work,
a plain function of text and ints, so a faster engine can replace its inside
later. `run_sweep` runs the missing samples in this process (`workers=0`), on
a local Dask cluster of worker processes (the default), or on an existing
Dask scheduler. Chunks are sized from the measured cost per sample so that a
task holds about `TARGET_CHUNK_S` seconds of work: one sample per task for a
10-15 s run, about 8 for a 0.6 s one; never more than an even share of what
is left. The first tasks hold one sample each, to measure the cost. The
driver keeps two tasks per worker in flight and commits each chunk's rows as
soon as the chunk returns, so a row reaches the DB at most about
`TARGET_CHUNK_S` after its sample finished (`--chunk-size 1`: at once).

Storage: one SQLite file per sweep (WAL journal). Table `samples` has one row
per sample; table `config` holds the sweep's configuration. Re-running the
same command skips the finished samples; a larger --samples extends the
sweep; any other difference in the configuration is refused with the key
that differs. A killed driver loses at most its in-flight chunks: committed
rows are durable (WAL, `synchronous=NORMAL`: safe against a killed process;
the last transactions may be lost only to an OS crash or power cut).
"""

from __future__ import annotations

import contextlib
import json
import math
import sqlite3
import time
import uuid
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import yaml
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import RandomSimulation

from fjr_drake.diagram import collect, load_gain, make_simulator
from fjr_drake.experiment import evaluate, jsonable, target_failures
from fjr_drake.metrics import METRIC_NAMES
from fjr_drake.scenario import (
    CONTROLLERS,
    PlantSpec,
    Scenario,
    dump_scenario,
    scenario_from_yaml,
)
from fjr_drake.uncertainty import FACTORS, Uncertainty, dump_uncertainty, uncertainty_from_yaml

#: Version of the DB layout and of the config's meaning; a DB of another format is refused.
FORMAT = 1
STATUS_OK, STATUS_FAILED = "ok", "failed"
#: Metrics stored per sample: NOTES.md's table plus the empirical L2 gain and gamma.
STORED_METRICS = (*METRIC_NAMES, "l2_gain", "gamma")
#: A task aims at about this much work (s): per-task overhead is then negligible,
#: and a killed driver loses little.
TARGET_CHUNK_S = 5.0
SWEEP_ENGINES = ("drake", "batched")
#: Samples per batched simulation. Blocks are fixed by sample id (block b holds
#: ids b*B .. b*B+B-1), so a sample's numbers never depend on N, the chunking
#: or the workers: the whole block is simulated even when fewer ids are asked.
DEFAULT_BLOCK = 64
MAX_CHUNK = 256
#: Tasks kept in flight per worker (one running, one queued).
IN_FLIGHT_PER_WORKER = 2
#: `client.submit(retries=...)`: reruns of a task that raised. A task whose
#: worker died is rescheduled by Dask itself (`distributed.scheduler.allowed-failures`).
TASK_RETRIES = 2


def sample_seed(seed: int, k: int) -> int:
    """The seed of sample k of a sweep with master `seed` (a uint32)."""
    words = np.random.SeedSequence(int(seed), spawn_key=(int(k),)).generate_state(1, np.uint32)
    return int(words[0])


# --------------------------------------------------------------------------- #
# Configuration
# --------------------------------------------------------------------------- #


@dataclass
class SweepConfig:
    """What defines a sweep's samples (N is not part of it: a sweep can be extended)."""

    seed: int = 0
    controller: str = "proposed"
    scenario: Scenario = field(default_factory=Scenario)  # the base run; its plant is nominal
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    # "drake": each sample through RandomSimulation (modular diagram);
    # "batched": blocks of `block` samples advance together in the fused engine.
    engine: str = "drake"
    block: int = DEFAULT_BLOCK

    def __post_init__(self) -> None:
        if self.engine not in SWEEP_ENGINES:
            raise ValueError(f"--engine must be one of {SWEEP_ENGINES}, got {self.engine!r}")
        if not (isinstance(self.block, int) and self.block >= 1):
            raise ValueError(f"--block must be an integer >= 1, got {self.block!r}")
        if self.engine == "batched" and self.scenario.realism.enabled:
            raise ValueError(
                "--engine batched models no sampling, saturation or sensors; "
                "use --engine drake for a scenario with a realism section"
            )
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**63):
            raise ValueError(f"--seed must be an integer >= 0, got {self.seed!r}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"--controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.scenario.plant != PlantSpec():
            raise ValueError(
                "the base scenario of a sweep must have the nominal plant (all factors 1): "
                "the uncertainty model samples the plant"
            )
        self.scenario = replace(self.scenario, controller=self.controller)

    def to_json(self) -> str:
        """The config as JSON text; scenario and uncertainty as YAML (they do not pickle)."""
        return json.dumps(
            {
                "format": FORMAT,
                "seed": self.seed,
                "controller": self.controller,
                "scenario": dump_scenario(self.scenario),
                "uncertainty": dump_uncertainty(self.uncertainty),
                "engine": self.engine,
                "block": self.block,
            },
            sort_keys=True,
        )

    @classmethod
    def from_json(cls, text: str) -> SweepConfig:
        data = json.loads(text)
        if data.get("format") != FORMAT:
            raise ValueError(f"sweep config format {data.get('format')!r}, expected {FORMAT}")
        return cls(
            seed=data["seed"],
            controller=data["controller"],
            scenario=scenario_from_yaml(data["scenario"]),
            uncertainty=uncertainty_from_yaml(data["uncertainty"]),
            engine=data.get("engine", "drake"),
            block=data.get("block", DEFAULT_BLOCK),
        )

    def identity(self) -> dict:
        """Plain nested values compared between a command and a DB."""
        return {
            "format": FORMAT,
            "seed": self.seed,
            "controller": self.controller,
            "scenario": yaml.safe_load(dump_scenario(self.scenario)),
            "uncertainty": self.uncertainty.to_plain(),
            "engine": self.engine,
            # the block fixes which samples share a batched simulation (and so
            # the step sizes); it is no part of a per-sample sweep's identity
            "block": self.block if self.engine == "batched" else None,
        }

    def sample_scenario(self, k: int, factors: dict[str, float]) -> Scenario:
        """Sample k as an ordinary scenario: the base run with the sampled plant factors.

        Its `seed` (which drives the sensor noise of a realism section) is the
        sample's own seed, so samples see independent noise."""
        return replace(
            self.scenario,
            name=f"sample{k:06d}",
            plant=PlantSpec(**factors),
            seed=sample_seed(self.seed, k),
        )


def _differences(a, b, prefix: str = "") -> Iterator[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in a or key not in b:
                yield name
            else:
                yield from _differences(a[key], b[key], name)
    elif a != b:
        yield prefix or "(config)"


def _lookup(tree, dotted: str):
    for part in dotted.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return "(absent)"
        tree = tree[part]
    return tree


# --------------------------------------------------------------------------- #
# One sample, one chunk (the unit of work on a worker)
# --------------------------------------------------------------------------- #


def draw_factors(config: SweepConfig, k: int) -> dict[str, float]:
    """The factors of sample k, as the simulator factory draws them."""
    return config.uncertainty.sample(RandomGenerator(sample_seed(config.seed, k)))


def _failure_text(exc: BaseException) -> str:
    lines = [line for line in str(exc).strip().splitlines() if line.strip()]
    return f"{type(exc).__name__}: {lines[-1][:300] if lines else ''}".rstrip(": ")


def _row(config, k, seed, factors, status, error, metrics, wall_s) -> dict:
    plant = PlantSpec(**factors).params().to_dict() if factors else {}
    return {
        "sample_id": int(k),
        "seed": int(seed),
        "controller": config.controller,
        "status": status,
        "error": error,
        "params": {"factors": factors, "plant": plant},
        "metrics": {name: metrics.get(name, math.nan) for name in STORED_METRICS},
        "wall_s": float(wall_s),
    }


def run_sample(config: SweepConfig, k: int, gain=None) -> dict:
    """Sample k through `RandomSimulation`; never raises for a failing run."""
    seed = sample_seed(config.seed, k)
    box: dict = {}

    def make_simulator_k(generator: RandomGenerator):
        factors = config.uncertainty.sample(generator)
        scenario = config.sample_scenario(k, factors)
        run = make_simulator(scenario, gain=gain, params=scenario.plant.params())
        box.update(factors=factors, run=run)
        run.start = time.perf_counter()  # the divergence monitor's wall-clock budget
        return run.simulator

    def output(system, context) -> float:
        # The run of this sample only (captured by the factory): safe in parallel.
        box["evaluation"] = evaluate(collect(box["run"], context))
        return float(box["evaluation"]["rms_error"])

    start = time.perf_counter()
    try:
        RandomSimulation(make_simulator_k, output, config.scenario.t_end, RandomGenerator(seed))
        ev = box["evaluation"]
        status = STATUS_OK if ev["ok"] else STATUS_FAILED
        error, metrics = ev["error"], ev
    except Exception as exc:  # a crashing sample is a result, not the end of the sweep
        status, error, metrics = STATUS_FAILED, _failure_text(exc), {}
    factors = box.get("factors")
    if factors is None:
        try:
            factors = draw_factors(config, k)
        except Exception:
            factors = {}
    return _row(config, k, seed, factors, status, error, metrics, time.perf_counter() - start)


def run_chunk(config_json: str, sample_ids: list[int]) -> list[dict]:
    """Run the samples `sample_ids` of the sweep `config_json`; one JSON-able row each.

    The Dask task. A faster engine may replace its inside: the contract is
    only "same config and ids in, the same rows out".
    """
    config = SweepConfig.from_json(config_json)
    gain = load_gain(config.scenario) if config.controller == "proposed" else None
    if config.engine == "batched":
        return [jsonable(row) for row in run_blocks(config, sample_ids, gain)]
    return [jsonable(run_sample(config, k, gain)) for k in sample_ids]


def block_of(config: SweepConfig, k: int) -> int:
    return k // config.block


def run_blocks(config: SweepConfig, sample_ids: list[int], gain=None) -> list[dict]:
    """The batched engine: each block of `config.block` samples in one fused simulation.

    The factors are drawn exactly as the per-sample path draws them (the same
    generator, the same order), so the parameters are identical; the metrics
    agree with the per-sample path within the integration tolerance (the step
    sizes are shared within a block). If a block's simulation fails (one
    sample diverges and stops it), each of its samples is re-run on its own in
    the fused engine, so that one bad plant does not fail its neighbours.
    """
    from fjr_drake.fused import simulate_batch

    wanted = set(sample_ids)
    rows = []
    for b in sorted({block_of(config, k) for k in sample_ids}):
        ids = list(range(b * config.block, (b + 1) * config.block))
        factors = [draw_factors(config, k) for k in ids]
        scenarios = [config.sample_scenario(k, f) for k, f in zip(ids, factors, strict=True)]
        params = [sc.plant.params() for sc in scenarios]
        start = time.perf_counter()
        batch = simulate_batch(config.scenario, params, gain=gain)
        per_sample = (time.perf_counter() - start) / len(ids)
        for i, k in enumerate(ids):
            if k not in wanted:
                continue
            if batch.ok:
                result, wall = batch.result(i), per_sample
            else:
                t0 = time.perf_counter()
                result = simulate_batch(scenarios[i], [params[i]], gain=gain).result(0)
                wall = time.perf_counter() - t0
            result.scenario = scenarios[i]
            try:
                ev = evaluate(result)
                status = STATUS_OK if ev["ok"] else STATUS_FAILED
                error, metrics = ev["error"], ev
            except Exception as exc:
                status, error, metrics = STATUS_FAILED, _failure_text(exc), {}
            seed = sample_seed(config.seed, k)
            rows.append(_row(config, k, seed, factors[i], status, error, metrics, wall))
    return rows


def chunk_ids(config: SweepConfig, pending: deque, size: int) -> list[int]:
    """The next chunk from `pending`: `size` ids, or for the batched engine one block."""
    if config.engine != "batched":
        return [pending.popleft() for _ in range(min(size, len(pending)))]
    first = pending.popleft()
    ids = [first]
    while pending and block_of(config, pending[0]) == block_of(config, first):
        ids.append(pending.popleft())
    return ids


def failed_row(config: SweepConfig, k: int, error: str) -> dict:
    """The row of a sample whose task could not complete (e.g. it killed its worker)."""
    try:
        factors = draw_factors(config, k)
    except Exception:
        factors = {}
    seed = sample_seed(config.seed, k)
    return jsonable(_row(config, k, seed, factors, STATUS_FAILED, error, {}, 0.0))


# --------------------------------------------------------------------------- #
# Success rule
# --------------------------------------------------------------------------- #


def judge(row: dict) -> list[str]:
    """Why a sample is not a success (empty: success).

    Success: the run finished, every metric of NOTES.md's table is finite, and
    the perturbed-case targets of the paper's experiment hold
    (`experiment.PERTURBED_TARGETS` and `PEAK_TORQUE_LIMIT`), for either
    controller.
    """
    if row["status"] != STATUS_OK:
        return [f"run failed: {row['error']}"]
    metrics = {k: (math.nan if v is None else v) for k, v in row["metrics"].items()}
    failures = [
        f"{k} is not finite"
        for k in METRIC_NAMES
        if not (isinstance(metrics.get(k), int | float) and math.isfinite(metrics[k]))
    ]
    for failure in target_failures(metrics, case="perturbed"):
        if failure not in failures:
            failures.append(failure)
    return failures


# --------------------------------------------------------------------------- #
# SQLite store
# --------------------------------------------------------------------------- #

_SCHEMA = """
CREATE TABLE IF NOT EXISTS config (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS samples (
    sample_id INTEGER PRIMARY KEY,
    seed INTEGER NOT NULL,
    controller TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    error TEXT NOT NULL,
    params_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL,
    wall_s REAL NOT NULL,
    finished_utc TEXT NOT NULL
);
"""


class SweepStore:
    """One sweep's SQLite file: `config` (key, value) and `samples` (one row per sample)."""

    def __init__(self, path: str | Path, create: bool = True):
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise FileNotFoundError(f"sweep DB not found: {self.path}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=NORMAL")
            if create:
                self._conn.executescript(_SCHEMA)
            tables = {r[0] for r in self._conn.execute("SELECT name FROM sqlite_master")}
        except sqlite3.DatabaseError as exc:
            raise ValueError(f"{self.path} is not a sweep DB: {exc}") from None
        if not {"config", "samples"} <= tables:
            self._conn.close()
            raise ValueError(f"{self.path} is not a sweep DB (no `config` and `samples` tables)")

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- config ------------------------------------------------------------ #

    def meta(self) -> dict[str, str]:
        return dict(self._conn.execute("SELECT key, value FROM config"))

    def config(self) -> SweepConfig:
        meta = self.meta()
        if "config_json" not in meta:
            raise ValueError(f"{self.path} holds no sweep configuration")
        return SweepConfig.from_json(meta["config_json"])

    def open_sweep(self, config: SweepConfig, samples: int) -> None:
        """Record `config` in a new DB, or check it against the DB's; extend N if larger."""
        with self._transaction():  # BEGIN IMMEDIATE: read and write under one lock
            meta = self.meta()
            if "config_json" not in meta:
                from importlib.metadata import version

                from fjr_drake import __version__

                values = {
                    "format": str(FORMAT),
                    "config_json": config.to_json(),
                    "created_utc": _now(),
                    "fjr_drake_version": __version__,
                    "drake_version": version("drake"),
                    "samples": str(samples),
                }
            else:
                stored = json.loads(meta["config_json"])
                if stored.get("format") != FORMAT:
                    raise ValueError(
                        f"{self.path} was written by sweep format {stored.get('format')}, "
                        f"this is format {FORMAT}; use another --db"
                    )
                self._check_same(SweepConfig.from_json(meta["config_json"]), config)
                values = {"samples": str(max(samples, int(meta.get("samples", 0))))}
            self._conn.executemany(
                "INSERT OR REPLACE INTO config (key, value) VALUES (?, ?)", values.items()
            )

    def _check_same(self, stored: SweepConfig, new: SweepConfig) -> None:
        a, b = stored.identity(), new.identity()
        # Shallow keys first: a different --seed says so before the scenario's details.
        diffs = sorted(_differences(a, b), key=lambda d: (d.count("."), d))
        if diffs:
            shown = "; ".join(
                f"{d} is {_lookup(a, d)!r} in the DB but {_lookup(b, d)!r} here" for d in diffs[:3]
            )
            more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
            raise ValueError(
                f"{self.path} holds a sweep with another configuration: {shown}{more}. "
                "Re-run with the DB's options to resume it, or use another --db."
            )

    # -- samples ----------------------------------------------------------- #

    def done_ids(self) -> set[int]:
        return {r[0] for r in self._conn.execute("SELECT sample_id FROM samples")}

    def put(self, rows: list[dict]) -> None:
        """Insert rows in one transaction, committed on return."""
        now = _now()
        with self._transaction():
            self._conn.executemany(
                "INSERT OR REPLACE INTO samples (sample_id, seed, controller, status, error, "
                "params_json, metrics_json, wall_s, finished_utc) VALUES (?,?,?,?,?,?,?,?,?)",
                [
                    (
                        r["sample_id"],
                        r["seed"],
                        r["controller"],
                        r["status"],
                        r["error"],
                        json.dumps(r["params"], sort_keys=True, allow_nan=False),
                        json.dumps(r["metrics"], sort_keys=True, allow_nan=False),
                        r["wall_s"],
                        now,
                    )
                    for r in rows
                ],
            )

    def rows(self) -> list[dict]:
        """All rows, by sample_id; JSON nulls (non-finite metrics) read back as nan."""
        out = []
        for sid, seed, ctrl, status, error, params, metrics, wall in self._conn.execute(
            "SELECT sample_id, seed, controller, status, error, params_json, metrics_json, "
            "wall_s FROM samples ORDER BY sample_id"
        ):
            metrics = {k: (math.nan if v is None else v) for k, v in json.loads(metrics).items()}
            out.append(
                dict(
                    sample_id=sid,
                    seed=seed,
                    controller=ctrl,
                    status=status,
                    error=error,
                    params=json.loads(params),
                    metrics=metrics,
                    wall_s=wall,
                )
            )
        return out

    @contextlib.contextmanager
    def _transaction(self):
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


# --------------------------------------------------------------------------- #
# The driver
# --------------------------------------------------------------------------- #


@dataclass
class SweepSummary:
    """What one `run_sweep` call did."""

    db: Path
    samples: int  # requested N
    skipped: int  # already in the DB
    ran: int  # rows committed by this call
    failed: int  # of those, status 'failed'
    wall_s: float
    workers: int  # 0: in this process

    @property
    def rate(self) -> float:
        """Samples per second of this call (wall clock)."""
        return self.ran / self.wall_s if self.wall_s > 0 else math.nan


def default_workers() -> int:
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


# Preloaded into local worker processes: Ctrl-C reaches the whole process group,
# and the driver, not each worker, handles it (it closes the cluster).
_WORKER_IGNORES_SIGINT = "import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None):
    """A Dask client: on the scheduler at `scheduler`, or on a new local cluster of
    `workers` single-threaded worker processes (closed on exit)."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler, timeout="30s") as client:
            yield client
        return
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"a local Dask cluster needs --workers >= 1, got {workers}")
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
            preload=[_WORKER_IGNORES_SIGINT],
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_sweep(
    db: str | Path,
    samples: int,
    config: SweepConfig,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    chunk_size: int | None = None,
    progress: bool = True,
) -> SweepSummary:
    """Run the samples 0..samples-1 of `config` that `db` does not hold yet.

    `workers=0` runs them in this process; otherwise they run on `client`, on
    the Dask scheduler at `scheduler`, or on a new local cluster of `workers`
    processes (default: one per CPU). `chunk_size` fixes the samples per task
    (default: sized from the measured cost, see the module docstring); it never
    changes the results.
    """
    from tqdm import tqdm

    if not (isinstance(samples, int) and samples >= 1):
        raise ValueError(f"--samples must be an integer >= 1, got {samples!r}")
    if chunk_size is not None and chunk_size < 1:
        raise ValueError(f"--chunk-size must be >= 1, got {chunk_size}")
    if workers is not None and workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    start = time.perf_counter()
    with SweepStore(db) as store:
        store.open_sweep(config, samples)
        done = store.done_ids()
        todo = [k for k in range(samples) if k not in done]
        skipped = samples - len(todo)
        bar = tqdm(
            total=samples,
            initial=skipped,
            desc=f"sweep {config.controller}",
            unit="sample",
            disable=not progress,
            dynamic_ncols=True,
        )
        counts = {"ran": 0, "failed": 0}

        def commit(rows):
            store.put(rows)
            counts["ran"] += len(rows)
            counts["failed"] += sum(r["status"] != STATUS_OK for r in rows)
            bar.update(len(rows))

        n_workers = 0
        try:
            if not todo:
                pass
            elif client is None and not scheduler and workers == 0:
                config_json = config.to_json()
                queue = deque(todo)
                while queue:
                    commit(run_chunk(config_json, chunk_ids(config, queue, 1)))
            elif client is not None:
                n_workers = _run_on_dask(client, config, todo, commit, chunk_size)
            else:
                with dask_client(workers, scheduler) as own:
                    n_workers = _run_on_dask(own, config, todo, commit, chunk_size)
        finally:
            bar.close()
    return SweepSummary(
        Path(db),
        samples,
        skipped,
        counts["ran"],
        counts["failed"],
        time.perf_counter() - start,
        n_workers,
    )


class _Chunker:
    """Chunk sizes: about TARGET_CHUNK_S of work, spread so that every worker has a share."""

    def __init__(self, fixed: int | None):
        self.fixed = fixed
        self.rows = 0
        self.seconds = 0.0

    def observe(self, rows: list[dict]) -> None:
        self.rows += len(rows)
        self.seconds += sum(r["wall_s"] for r in rows)

    def size(self, remaining: int, workers: int) -> int:
        if self.fixed is not None:
            return self.fixed
        if self.rows == 0:
            return 1  # probe the cost first
        per_sample = max(self.seconds / self.rows, 1e-6)
        size = min(MAX_CHUNK, max(1, int(TARGET_CHUNK_S / per_sample)))
        fair = math.ceil(remaining / (IN_FLIGHT_PER_WORKER * max(workers, 1)))
        return max(1, min(size, fair))


class SweepClusterError(RuntimeError):
    """The cluster could not run the sweep's tasks (not a failing sample); rows so far are kept."""


def _run_on_dask(client, config: SweepConfig, todo: list[int], commit, chunk_size) -> int:
    """Feed chunks of `todo` to the cluster, committing rows as chunks complete.

    Returns the number of workers seen. Failing samples never fail a task
    (`run_sample` records them). A task that kills its worker is rescheduled
    by Dask until `distributed.scheduler.allowed-failures`; then a chunk is
    split into single samples, and a single sample that still kills its
    worker (a hard crash) is stored as failed, with the reason. Any other
    task error (e.g. fjr_drake missing on a remote worker) is a problem of the
    cluster, not of a sample: the sweep stops with `SweepClusterError`, keeping
    the committed rows.
    """
    from distributed import KilledWorker, as_completed

    if not client.nthreads():
        try:
            client.wait_for_workers(1, timeout=120)
        except TimeoutError:
            raise ValueError(f"no Dask worker joined {client.scheduler.address} in 120 s") from None
    config_json = config.to_json()
    pending = deque(todo)
    chunker = _Chunker(chunk_size)
    tag = uuid.uuid4().hex[:8]
    live: dict = {}  # key -> (future, sample ids)
    futures = as_completed()
    workers = max(1, len(client.nthreads()))
    checked = time.monotonic()

    def submit(ids: list[int]) -> None:
        key = f"fjr-sweep-{tag}-{ids[0]}-{len(ids)}"
        future = client.submit(
            run_chunk, config_json, ids, key=key, retries=TASK_RETRIES, pure=False
        )
        live[future.key] = (future, ids)
        futures.add(future)

    def top_up() -> None:
        while pending and len(live) < IN_FLIGHT_PER_WORKER * workers:
            submit(chunk_ids(config, pending, chunker.size(len(pending), workers)))

    try:
        top_up()
        for future in futures:
            _, ids = live.pop(future.key)
            if future.status == "error":
                exc = future.exception()
                if not isinstance(exc, KilledWorker):
                    raise SweepClusterError(
                        f"a sweep task failed on the cluster ({_failure_text(exc)}); "
                        "finished samples are kept, re-run the command to resume"
                    ) from exc
                if len(ids) > 1:
                    for k in ids:
                        submit([k])
                    continue
                reason = f"the sample killed its Dask worker repeatedly ({_failure_text(exc)})"
                rows = [failed_row(config, ids[0], reason)]
            else:
                rows = future.result()  # raises if the cluster cancelled it
            future.release()
            commit(rows)
            chunker.observe(rows)
            if time.monotonic() - checked > 5.0:  # clusters may grow or shrink
                workers, checked = max(1, len(client.nthreads())), time.monotonic()
            top_up()
    finally:
        if live:  # interrupted: leave no work running on a shared cluster
            client.cancel([f for f, _ in live.values()])
    return workers


# --------------------------------------------------------------------------- #
# Replay and curve sweeps
# --------------------------------------------------------------------------- #


def replay_scenario(db: str | Path, k: int) -> tuple[Scenario, dict | None]:
    """Sample k of the sweep in `db` as an ordinary scenario, and its stored row (if run).

    The factors are redrawn from the sample's seed and checked against the
    stored ones, so `simulate(scenario)` (or `fjr run`) repeats the sample
    exactly.
    """
    if not (isinstance(k, int) and k >= 0):
        raise ValueError(f"--sample must be an integer >= 0, got {k!r}")
    with SweepStore(db, create=False) as store:
        config = store.config()
        stored = next((r for r in store.rows() if r["sample_id"] == k), None)
    factors = draw_factors(config, k)
    if stored is not None and stored["params"]["factors"] != factors:
        raise ValueError(
            f"sample {k}: the factors redrawn from its seed differ from the stored ones "
            f"({factors} != {stored['params']['factors']}); the DB was written by another version"
        )
    return config.sample_scenario(k, factors), stored


def replay_differences(stored: dict, row: dict) -> list[str]:
    """Where a replayed `experiment.evaluate` row differs from the stored sample (empty: same)."""
    diffs = []
    status = STATUS_OK if row["ok"] else STATUS_FAILED
    if status != stored["status"]:
        diffs.append(f"status {status!r} != stored {stored['status']!r}")
    for name in STORED_METRICS:
        a, b = row.get(name), stored["metrics"].get(name)
        a = math.nan if a is None else a
        b = math.nan if b is None else b
        if not (a == b or (math.isnan(a) and math.isnan(b))):
            diffs.append(f"{name} = {a!r} != stored {b!r}")
    return diffs


def curve_db(out: str | Path, controller: str, level: float) -> Path:
    """The DB of one point of the robustness curve."""
    return Path(out) / f"{controller}_level{level:g}.db"


def parse_levels(text: str) -> list[float]:
    """`0.1,0.2,0.3` -> [0.1, 0.2, 0.3]; each a valid +-level."""
    from fjr_drake.uncertainty import uniform_factor

    try:
        levels = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--levels must be comma-separated numbers, got {text!r}") from None
    if not levels:
        raise ValueError("--levels is empty")
    for level in levels:
        uniform_factor(level)  # raises for a level outside [0, 1)
    return sorted(set(levels))


def run_curve(
    out: str | Path,
    levels: list[float],
    samples: int,
    seed: int = 0,
    controllers=CONTROLLERS,
    scenario: Scenario | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> list[SweepSummary]:
    """One sweep per (controller, level), uniform +-level on every factor, on one cluster.

    Each point is an ordinary, resumable sweep DB under `out` (`curve_db`).
    """
    scenario = Scenario() if scenario is None else scenario
    configs = [
        (
            curve_db(out, ctrl, level),
            SweepConfig(seed, ctrl, scenario, Uncertainty.uniform(level)),
        )
        for ctrl in controllers
        for level in levels
    ]
    summaries = []
    if workers == 0 and not scheduler:
        for db, config in configs:
            summaries.append(run_sweep(db, samples, config, workers=0, progress=progress))
        return summaries
    with dask_client(workers, scheduler) as client:
        for db, config in configs:
            summaries.append(run_sweep(db, samples, config, client=client, progress=progress))
    return summaries


__all__ = [
    "FACTORS",
    "SweepClusterError",
    "SweepConfig",
    "SweepStore",
    "SweepSummary",
    "dask_client",
    "judge",
    "replay_scenario",
    "run_chunk",
    "run_curve",
    "run_sample",
    "run_sweep",
    "sample_seed",
]
