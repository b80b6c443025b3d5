"""The sweep's driver: run the missing samples in this process or on a Dask cluster.

`run_sweep` runs the missing samples in this process (`workers=0`), on a local
Dask cluster of worker processes (the default), or on an existing Dask
scheduler. Chunks are sized from the measured cost per sample so that a task
holds about `TARGET_CHUNK_S` seconds of work: one sample per task for a 10-15 s
run, about 8 for a 0.6 s one; never more than an even share of what is left.
The first tasks hold one sample each, to measure the cost. The driver keeps
two tasks per worker in flight and commits each chunk's rows as soon as the
chunk returns, so a row reaches the DB at most about `TARGET_CHUNK_S` after
its sample finished (`--chunk-size 1`: at once). A killed driver loses at
most its in-flight chunks.
"""

from __future__ import annotations

import contextlib
import math
import time
import uuid
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from fjr_drake.errors import SweepClusterError
from fjr_drake.sim.results import failure_text
from fjr_drake.studies.sweep.config import STATUS_OK, SweepConfig
from fjr_drake.studies.sweep.store import SweepStore
from fjr_drake.studies.sweep.worker import block_of, failed_row, run_chunk

__all__ = ["SweepSummary", "chunk_ids", "dask_client", "default_workers", "run_sweep"]

#: A task aims at about this much work (s): per-task overhead is then negligible,
#: and a killed driver loses little.
TARGET_CHUNK_S = 5.0
MAX_CHUNK = 256
#: Tasks kept in flight per worker (one running, one queued).
IN_FLIGHT_PER_WORKER = 2
#: `client.submit(retries=...)`: reruns of a task that raised. A task whose
#: worker died is rescheduled by Dask itself (`distributed.scheduler.allowed-failures`).
TASK_RETRIES = 2


def chunk_ids(config: SweepConfig, pending: deque, size: int) -> list[int]:
    """The next chunk from `pending`: `size` ids, or for the batched engine one block."""
    if config.engine != "batched":
        return [pending.popleft() for _ in range(min(size, len(pending)))]
    first = pending.popleft()
    ids = [first]
    while pending and block_of(config, pending[0]) == block_of(config, first):
        ids.append(pending.popleft())
    return ids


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
                        f"a sweep task failed on the cluster ({failure_text(exc)}); "
                        "finished samples are kept, re-run the command to resume"
                    ) from exc
                if len(ids) > 1:
                    for k in ids:
                        submit([k])
                    continue
                reason = f"the sample killed its Dask worker repeatedly ({failure_text(exc)})"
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
