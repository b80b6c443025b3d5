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

What survives what (README, "Faults"):

- Several drivers on one DB share the work: each claims the samples it is about
  to run (a lease in the DB, `SweepStore.claim`) and waits, at the end, for the
  samples others hold; a killed driver's samples are taken over (at once on
  the same machine, else when its lease lapses).
- A task whose worker dies is rescheduled by Dask; after
  `distributed.scheduler.allowed-failures` deaths Dask gives up on it
  (KilledWorker): a chunk is then split into single samples, and a single sample
  is submitted again, `LOST_AFTER` times in all; then it is stored as `lost`, no
  result, and the command ends with an error that says to re-run it. A worker's
  death is never a sample's `failed` result.
- Every `CHECK_S` the driver counts the workers. A local cluster with fewer
  workers than it started with is scaled back up (Dask's SpecCluster forgets a
  worker that is not back within `distributed.deploy.lost-worker-timeout`, and
  never replaces it); a cluster with no worker for `worker_timeout` seconds ends
  the sweep with SweepClusterError. The committed rows are kept in every case.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import queue
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from fjr_drake.errors import EnvironmentFault, SweepClusterError, one_line
from fjr_drake.sim.results import failure_text
from fjr_drake.studies.sweep.config import STATUS_LOST, STATUS_OK, SweepConfig, check_judgeable
from fjr_drake.studies.sweep.store import Heartbeat, SweepStore, check_writable
from fjr_drake.studies.sweep.worker import (
    ENVIRONMENT_ERRORS,
    block_of,
    lost_row,
    prepare,
    run_chunk,
    run_task,
)

__all__ = ["ClusterAccess", "SweepSummary", "dask_client", "default_workers", "run_sweep"]

#: A task aims at about this much work (s): per-task overhead is then negligible,
#: and a killed driver loses little.
TARGET_CHUNK_S = 5.0
MAX_CHUNK = 256
#: Tasks kept in flight per worker (one running, one queued).
IN_FLIGHT_PER_WORKER = 2
#: `client.submit(retries=...)`: reruns of a task that raised. A task whose
#: worker died is rescheduled by Dask itself (`distributed.scheduler.allowed-failures`).
TASK_RETRIES = 2
#: A single sample is submitted this many times in all while Dask gives up on it
#: (KilledWorker); then it is stored as `lost`.
LOST_AFTER = 3
#: How often (s) the driver looks at the cluster while it waits for tasks ...
CHECK_S = 1.0
#: ... and at most how often it scales a local cluster back up.
RESTORE_EVERY_S = 5.0
#: A cluster with no worker for this long (s) ends the sweep (`--worker-timeout`).
WORKER_TIMEOUT_S = 120.0
#: Connecting to a Dask scheduler gives up after this long (s).
CONNECT_TIMEOUT_S = 5.0
#: Waiting for samples that other drivers hold, the driver looks again this often (s).
POLL_S = 1.0
#: Tasks that the cluster forgot (cancelled: e.g. a restarted scheduler) are submitted
#: again; this many in one run end the sweep.
MAX_RESUBMITS = 50
#: A task's deadline: DEADLINE_FACTOR times its expected time (its samples times the mean
#: cost per sample so far, times the tasks a worker holds) plus DEADLINE_SLACK_S. The cost
#: per sample of a fused batch was at most 3.1x its median over a 1000-sample sweep and
#: 10.2x over a 2000-sample one run at load 7 to 9 on 2 cores (measured from the rows'
#: wall_s); with the factor 2 for the task queued ahead, 10x covers both, and the slack
#: covers a first task's start. Before the first result the cost is unknown: each sample
#: is expected to take the scenario's `max_wall_s`, by which any run stops by itself. A
#: task past its deadline (a stopped or hung worker) is cancelled and submitted again;
#: after LOST_AFTER submissions its sample is stored `lost`.
DEADLINE_FACTOR = 10.0
DEADLINE_SLACK_S = 30.0
#: Closing the local cluster waits at most this long (s), then kills its workers.
CLOSE_TIMEOUT_S = 30.0
#: With no row committed for this long (s), the driver prints what it waits for.
STALL_REPORT_S = 60.0
#: The heartbeat TTL of the local cluster's workers: a worker that has not been heard from
#: for this long (stopped with SIGSTOP, frozen) is removed and its tasks run elsewhere.
#: Dask's default is 5 min, checked every 5 min (so about 10 min); its heartbeats come
#: every 0.5 s on a small cluster, and Dask keeps the TTL at least 10 of them.
LOCAL_WORKER_TTL_S = 15.0


@dataclass
class SweepSummary:
    """What one `run_sweep` call did."""

    db: Path
    samples: int  # requested N
    skipped: int  # already in the DB
    ran: int  # results committed by this call
    failed: int  # of those, status 'failed'
    wall_s: float
    workers: int  # 0: in this process
    lost: int = 0  # samples this call stored as `lost` (their workers kept dying)
    by_others: int = 0  # results that other drivers committed meanwhile

    @property
    def rate(self) -> float:
        """Samples per second of this call (wall clock)."""
        return self.ran / self.wall_s if self.wall_s > 0 else math.nan


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


# Preloaded into local worker processes: Ctrl-C reaches the whole process group,
# and the driver, not each worker, handles it (it closes the cluster).
_WORKER_IGNORES_SIGINT = "import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"


@dataclass(frozen=True)
class ClusterAccess:
    """How the driver authenticates to its Dask cluster (README, "Several machines").

    The local cluster `fjr sweep` starts uses TLS with a certificate authority and
    certificates made for that run (`Security.temporary()`): its scheduler and workers
    accept only peers holding them, so another process (or user) that reaches their
    loopback ports can run nothing there. A remote `tls://` scheduler is reached with the
    user's certificates: `ca_file`, `cert`, `key` (`--tls-ca-file`, `--tls-cert`,
    `--tls-key`), or else Dask's own configuration (`distributed.comm.tls.ca-file`,
    `distributed.comm.tls.client.cert`, `...client.key`). `insecure` (`--insecure`): a
    local cluster on plain TCP, and a plain `tcp://` scheduler that is not on loopback is
    allowed (else refused: a Dask cluster runs whatever code it is sent)."""

    insecure: bool = False
    ca_file: str | None = None
    cert: str | None = None
    key: str | None = None

    def remote_security(self, scheduler: str):
        """The `Security` of a client to `scheduler`; refuses (one line) a plain address
        off loopback without `insecure`, and a tls:// one without certificates."""
        from distributed.comm import parse_address, parse_host_port
        from distributed.security import Security

        try:
            scheme, location = parse_address(scheduler)
            host = parse_host_port(location)[0] if scheme in ("tcp", "tls") else ""
        except (ValueError, TypeError) as exc:
            raise SweepClusterError(
                f"--scheduler {scheduler!r} is not a Dask address ({one_line(exc)}); "
                "e.g. tls://HOST:8786"
            ) from None
        given = [v for v in (self.ca_file, self.cert, self.key) if v]
        if scheme == "tls":
            for path in given:
                if not Path(path).is_file():
                    raise FileNotFoundError(f"TLS file not found: {path}")
            if given and len(given) < 3:
                raise ValueError(
                    "--tls-ca-file, --tls-cert and --tls-key go together: give all three"
                )
            security = (
                Security(
                    tls_ca_file=self.ca_file,
                    tls_client_cert=self.cert,
                    tls_client_key=self.key,
                    require_encryption=True,
                )
                if given
                else Security(require_encryption=True)
            )
            if not (security.tls_ca_file and security.tls_client_cert):
                raise ValueError(
                    f"--scheduler {scheduler} needs the cluster's CA certificate and a client "
                    "certificate and key: --tls-ca-file, --tls-cert and --tls-key (or Dask's "
                    'distributed.comm.tls configuration); README, "Several machines"'
                )
            try:  # read the files now: ssl's own words for a bad one are "PEM lib"
                security.get_connection_args("client")
            except (OSError, ValueError) as exc:
                files = ", ".join(
                    f"{flag} {path}"
                    for flag, path in (
                        ("--tls-ca-file", security.tls_ca_file),
                        ("--tls-cert", security.tls_client_cert),
                        ("--tls-key", security.tls_client_key or security.tls_client_cert),
                    )
                )
                raise ValueError(
                    f"cannot use the TLS files ({files}): {one_line(exc)}; they must be PEM "
                    'files, the key the certificate\'s (README, "Several machines")'
                ) from None
            return security
        if given:
            raise ValueError(
                f"--tls-ca-file/--tls-cert/--tls-key need a tls:// --scheduler, got {scheduler}"
            )
        if not self.insecure and not (scheme == "tcp" and _loopback(host)):
            raise SweepClusterError(
                f"refusing --scheduler {scheduler}: a Dask cluster runs any code it is sent, "
                "and a plain connection off this machine lets anyone who reaches it in; use "
                'tls:// with certificates (README, "Several machines"), or --insecure on a '
                "network you trust"
            )
        return Security()


def _loopback(host: str) -> bool:
    """Whether `host` names this machine's loopback interface (127.0.0.0/8, ::1, localhost)."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@contextlib.contextmanager
def dask_client(
    workers: int | None = None, scheduler: str | None = None, access: ClusterAccess | None = None
):
    """A Dask client: on the scheduler at `scheduler`, or on a new local cluster of
    `workers` single-threaded worker processes (closed on exit), authenticated as
    `access` says (`ClusterAccess`; default: TLS with the run's own certificates). A
    scheduler that cannot be reached within `CONNECT_TIMEOUT_S`, or a local cluster that
    does not start, raises SweepClusterError."""
    import logging

    from distributed import Client, LocalCluster
    from distributed.security import Security

    access = ClusterAccess() if access is None else access
    if scheduler:
        security = access.remote_security(scheduler)
        _reachable(scheduler)
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s", security=security)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepClusterError(
                f"cannot reach the Dask scheduler at {scheduler}: {one_line(exc)}"
            ) from None
        except Exception as exc:  # something answered, but not a Dask scheduler
            raise SweepClusterError(
                f"no Dask scheduler at {scheduler} (the handshake failed: "
                f"{type(exc).__name__}: {one_line(exc)})"
            ) from None
        with client:
            yield client
        return
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"a local Dask cluster needs --workers >= 1, got {workers}")
    if access.insecure:
        secure: dict = {"protocol": "tcp://"}
    else:  # a CA and certificates of this run only, in memory (needs `cryptography`)
        secure = {"protocol": "tls://", "security": Security.temporary()}
    try:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            # No dashboard, and the scheduler's HTTP routes on a free loopback port:
            # its default, 8787, is taken by the first cluster on a machine.
            scheduler_kwargs={
                "dashboard_address": "127.0.0.1:0",
                "worker_ttl": f"{LOCAL_WORKER_TTL_S:g}s",
            },
            silence_logs=logging.ERROR,
            preload=[_WORKER_IGNORES_SIGINT],
            **secure,
        )
    except Exception as exc:
        raise SweepClusterError(
            f"could not start a local Dask cluster of {workers} workers: {one_line(exc)}"
        ) from None
    try:
        with Client(cluster) as client:
            yield client
    finally:
        _close_local_cluster(cluster)


def _close_local_cluster(cluster) -> None:
    """Close a local cluster within CLOSE_TIMEOUT_S; a worker that does not end by then
    (e.g. hung at start-up) is killed, with one line saying so."""
    import signal

    try:
        cluster.close(timeout=CLOSE_TIMEOUT_S)
        return
    except Exception:  # TimeoutError, or a worker that would not close
        pass
    killed = []
    for nanny in list(getattr(cluster, "workers", {}).values()):
        with contextlib.suppress(Exception):
            pid = nanny.process.process.pid
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
    print(
        f"fjr sweep: the local Dask cluster did not close within {CLOSE_TIMEOUT_S:g} s; "
        f"its worker processes {killed or ''} were killed",
        file=sys.stderr,
        flush=True,
    )


def _reachable(scheduler: str) -> None:
    """Fail at once, not after Dask's connect timeout, when nothing listens at a TCP
    scheduler address (Dask retries a refused connection until its timeout)."""
    import socket

    from distributed.comm import parse_address, parse_host_port

    try:
        scheme, location = parse_address(scheduler)
        if scheme not in ("tcp", "tls"):
            return
        host, port = parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise SweepClusterError(
            f"--scheduler {scheduler!r} is not a Dask address ({one_line(exc)}); "
            "e.g. tls://HOST:8786"
        ) from None
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except ConnectionRefusedError:
        raise SweepClusterError(
            f"cannot reach the Dask scheduler at {scheduler}: connection refused "
            "(no scheduler listens there)"
        ) from None
    except socket.gaierror as exc:
        raise SweepClusterError(
            f"cannot reach the Dask scheduler at {scheduler}: unknown host ({exc.strerror})"
        ) from None
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else one_line(exc)
        raise SweepClusterError(
            f"cannot reach the Dask scheduler at {scheduler}: {reason} "
            f"within {CONNECT_TIMEOUT_S:g} s"
        ) from None


def _todo(db: Path, config: SweepConfig, samples: int, retry_failed: bool):
    """(ids to run, failed ids to run again) from the DB as it is, read-only: a DB of
    another configuration is refused here, before a cluster starts or a file is made."""
    store = SweepStore.reader(db)
    if store is None:
        check_writable(db)  # says why a new DB cannot be made there, if it cannot
        return list(range(samples)), frozenset()
    with store:
        store.check_config(config)
        done = store.done_ids()
        retry = frozenset(store.ids_with_status("failed")) if retry_failed else frozenset()
    return [k for k in range(samples) if k not in done or k in retry], retry


def run_sweep(
    db: str | Path,
    samples: int,
    config: SweepConfig,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    chunk_size: int | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    worker_timeout: float = WORKER_TIMEOUT_S,
    desc: str = "",
    access: ClusterAccess | None = None,
) -> SweepSummary:
    """Run the samples 0..samples-1 of `config` that `db` does not hold yet.

    `workers=0` runs them in this process; otherwise they run on `client`, on
    the Dask scheduler at `scheduler`, or on a new local cluster of `workers`
    processes (default: one per CPU), authenticated as `access` says (`ClusterAccess`).
    `chunk_size` fixes the samples per task
    (default: sized from the measured cost, see the module docstring); it never
    changes the results. `retry_failed` also runs again the samples stored as
    `failed`. Other drivers may work on the same DB at the same time (leases).
    `desc` labels the progress bar (default: `sweep CONTROLLER`).
    """
    from tqdm import tqdm

    if not (isinstance(samples, int) and samples >= 1):
        raise ValueError(f"--samples must be an integer >= 1, got {samples!r}")
    if chunk_size is not None and chunk_size < 1:
        raise ValueError(f"--chunk-size must be >= 1, got {chunk_size}")
    if workers is not None and workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    if not (math.isfinite(worker_timeout) and worker_timeout > 0):
        raise ValueError(f"--worker-timeout must be > 0 s, got {worker_timeout!r}")
    check_judgeable(config.scenario)
    start = time.perf_counter()
    # the design file, the compiler, the cache: refused before a DB is made
    prepare(config, build=client is None and not scheduler)
    db = Path(db)
    todo, retry = _todo(db, config, samples, retry_failed)
    skipped = samples - len(todo)
    counts = {"ran": 0, "failed": 0, "lost": 0}
    n_workers = 0
    if todo:
        check_writable(db)
        in_process = client is None and not scheduler and workers == 0
        with contextlib.ExitStack() as stack:
            if not in_process and client is None:
                client = stack.enter_context(dask_client(workers, scheduler, access))
            store = stack.enter_context(SweepStore(db))
            store.open_sweep(config, samples)
            me = store.register_driver()
            stack.callback(_quietly, store.unregister_driver, me)  # after the heartbeat stops
            stack.enter_context(Heartbeat(db, me))
            bar = tqdm(
                total=samples,
                initial=skipped,
                desc=desc or f"sweep {config.controller}",
                unit="sample",
                disable=not progress,
                dynamic_ncols=True,
            )
            stack.callback(bar.close)

            def say(message: str) -> None:
                """A line on stderr that does not break the progress bar."""
                tqdm.write(f"fjr sweep: {message}", file=sys.stderr)

            def commit(rows):
                stored = store.put(rows, me, retry)
                results = [r for r in stored if r["status"] != STATUS_LOST]
                counts["ran"] += len(results)
                counts["failed"] += sum(r["status"] != STATUS_OK for r in results)
                counts["lost"] += len(stored) - len(results)
                bar.update(len(results))

            waiting = {"since": None, "said": 0.0}

            def idle():
                """Other drivers hold the remaining samples: wait for them (saying so every
                STALL_REPORT_S)."""
                now = time.monotonic()
                waiting["since"] = waiting["since"] or now
                if (
                    now - waiting["since"] > STALL_REPORT_S
                    and now - waiting["said"] > STALL_REPORT_S
                ):
                    waiting["said"] = now
                    say(
                        f"waiting for {len(work.pending)} samples that other drivers on {db} hold "
                        f"({now - waiting['since']:.0f} s so far; taken over if they make no "
                        "progress for their patience, or their heartbeat lapses)"
                    )
                time.sleep(POLL_S)
                bar.n = store.result_count(samples)
                bar.refresh()

            work = _Work(store, me, config, todo, retry)
            if in_process:
                config_json = config.to_json()
                rows_seen: list[dict] = []
                while work.pending:
                    ids = work.claim(1)
                    store.report_progress(me, _in_process_patience(config, rows_seen))
                    if ids:
                        try:
                            rows = run_chunk(config_json, ids)
                        except ENVIRONMENT_ERRORS as exc:
                            raise environment_stop(exc) from None
                        commit(rows)
                        rows_seen.extend(rows)
                    elif work.pending:
                        idle()
            else:
                n_workers = _run_on_dask(
                    client, config, work, commit, idle, chunk_size, worker_timeout, say
                )
            others = store.result_count(samples) - skipped - counts["ran"]
    else:
        others = 0
    return SweepSummary(
        db,
        samples,
        skipped,
        counts["ran"],
        counts["failed"],
        time.perf_counter() - start,
        n_workers,
        lost=counts["lost"],
        by_others=max(0, others),
    )


def _in_process_patience(config: SweepConfig, rows: list[dict]) -> float:
    """How long (s) peers wait for a sample of this (in-process) driver before taking it
    over: as a Dask task's deadline, for one sample."""
    per_sample = sum(r["wall_s"] for r in rows) / len(rows) if rows else config.scenario.max_wall_s
    return DEADLINE_FACTOR * per_sample + DEADLINE_SLACK_S


def environment_stop(exc: BaseException) -> EnvironmentFault:
    """The one-line error that ends a sweep whose samples the machine cannot run (`exc`, one
    of worker.ENVIRONMENT_ERRORS): nothing was stored for them, a re-run after the fix runs
    them."""
    cause = "out of memory" if isinstance(exc, MemoryError) else failure_text(exc)
    return EnvironmentFault(
        f"the sweep stopped, the machine cannot run its samples: {cause}. No row was stored "
        "for them (they are no results): re-run the same command after the fix"
    )


def _quietly(fn, *args) -> None:
    """Cleanup that must not hide the error being raised (a lease lapses anyway)."""
    with contextlib.suppress(Exception):
        fn(*args)


class _Work:
    """The samples this driver still has to see done, claimed from the DB chunk by chunk."""

    def __init__(self, store: SweepStore, driver: int, config: SweepConfig, todo, retry):
        self.store, self.driver, self.retry = store, driver, retry
        self.pending = list(todo)
        self.batched = config.engine == "batched"
        self.group = (lambda k: block_of(config, k)) if self.batched else None

    def claim(self, size: int) -> list[int]:
        """Up to `size` samples leased to this driver (the batched engine: one block's);
        [] when the rest is held by other drivers (or nothing is left)."""
        if not self.pending:
            return []
        size = len(self.pending) if self.batched else size
        claimed, settled = self.store.claim(self.driver, self.pending, size, self.group, self.retry)
        drop = settled | set(claimed)
        if drop:
            self.pending = [k for k in self.pending if k not in drop]
        return claimed


class _Chunker:
    """Chunk sizes: about TARGET_CHUNK_S of work, spread so that every worker has a share."""

    def __init__(self, fixed: int | None):
        self.fixed = fixed
        self.rows = 0
        self.seconds = 0.0

    def observe(self, rows: list[dict]) -> None:
        self.rows += len(rows)
        self.seconds += sum(r["wall_s"] for r in rows)

    def per_sample(self) -> float | None:
        """The mean cost of a sample so far (s); None before the first."""
        return max(self.seconds / self.rows, 1e-6) if self.rows else None

    def size(self, remaining: int, workers: int) -> int:
        if self.fixed is not None:
            return self.fixed
        if self.rows == 0:
            return 1  # probe the cost first
        per_sample = max(self.seconds / self.rows, 1e-6)
        size = min(MAX_CHUNK, max(1, int(TARGET_CHUNK_S / per_sample)))
        fair = math.ceil(remaining / (IN_FLIGHT_PER_WORKER * max(workers, 1)))
        return max(1, min(size, fair))


def _run_on_dask(client, config, work, commit, idle, chunk_size, worker_timeout, say) -> int:
    """Feed chunks of `work` to the cluster, committing rows as chunks complete.

    Returns the largest number of workers seen. Failing samples never fail a
    task (`run_sample` records them). For worker deaths and a cluster without
    workers, see the module docstring. Any other task error (e.g. fjr_drake
    missing on a remote worker) is a problem of the cluster, not of a sample:
    the sweep stops with `SweepClusterError`, keeping the committed rows.
    """
    from distributed import KilledWorker

    health = _ClusterHealth(client, worker_timeout, say)
    health.wait_for_a_worker()
    config_json = config.to_json()
    chunker = _Chunker(chunk_size)
    tag = uuid.uuid4().hex[:8]
    serial = itertools.count()
    live: dict = {}  # key -> (future, sample ids, submissions so far, submitted at)
    finished: queue.Queue = queue.Queue()  # futures, put by Dask's callback thread
    resubmits = 0

    def submit(ids: list[int], attempt: int = 0) -> None:
        key = f"fjr-sweep-{tag}-{next(serial)}-{ids[0]}-{len(ids)}"
        try:
            future = client.submit(
                run_task, config_json, ids, key=key, retries=TASK_RETRIES, pure=False
            )
        except Exception as exc:
            raise SweepClusterError(
                f"cannot submit sweep tasks to the cluster ({one_line(exc)}); "
                "finished samples are kept, re-run the command to resume"
            ) from None
        live[future.key] = (future, ids, attempt, time.monotonic())
        future.add_done_callback(finished.put)

    def top_up() -> None:
        while len(live) < IN_FLIGHT_PER_WORKER * health.workers:
            ids = work.claim(chunker.size(len(work.pending), health.workers))
            if not ids:
                return
            submit(ids)

    def outcome(future, ids: list[int], attempt: int) -> None:
        nonlocal resubmits
        status = future.status
        if status == "finished":
            try:
                rows = future.result()
            except Exception:  # forgotten between its end and now
                status = "cancelled"
            else:
                if isinstance(rows, BaseException):  # `run_task`: the machine, not the samples
                    raise environment_stop(rows)
                commit(rows)
                chunker.observe(rows)
                return
        if status == "error":
            exc = future.exception()
            if isinstance(exc, ENVIRONMENT_ERRORS):
                raise environment_stop(exc) from None
            if not isinstance(exc, KilledWorker):
                raise SweepClusterError(
                    f"a sweep task failed on the cluster ({failure_text(exc)}); "
                    "finished samples are kept, re-run the command to resume"
                ) from exc
            if len(ids) > 1:
                for k in ids:
                    submit([k])
            elif attempt + 1 < LOST_AFTER:
                submit(ids, attempt + 1)
            else:
                reason = (
                    f"lost: its Dask worker died under it {LOST_AFTER} times over "
                    f"({failure_text(exc)}): killed from outside (OOM killer, preemption) or "
                    "crashed by this sample; re-run the sweep to run it again"
                )
                commit([lost_row(config, ids[0], reason)])
            return
        # cancelled or lost: the cluster forgot the task (e.g. its scheduler restarted)
        resubmits += 1
        if resubmits > MAX_RESUBMITS:
            raise SweepClusterError(
                f"the Dask cluster dropped {resubmits} of the sweep's tasks; finished "
                "samples are kept, re-run the command to resume"
            )
        submit(ids, attempt)

    def deadline(ids: list[int]) -> float:
        per_sample = chunker.per_sample() or config.scenario.max_wall_s
        expected = per_sample * len(ids) * IN_FLIGHT_PER_WORKER
        return DEADLINE_FACTOR * expected + DEADLINE_SLACK_S

    def max_deadline() -> float:
        return max((deadline(e[1]) for e in live.values()), default=deadline([0]))

    def overdue() -> None:
        """Cancel and resubmit the tasks past their deadline (then `lost`, as for deaths)."""
        now = time.monotonic()
        for key, (future, ids, attempt, submitted) in list(live.items()):
            limit = deadline(ids)
            if now - submitted <= limit:
                continue
            live.pop(key)
            where = _processing_on(client, key)
            with contextlib.suppress(Exception):
                client.cancel([future])
            restarted = where is not None and _restart_worker(client, where)
            say(
                f"a task of {len(ids)} samples (from {ids[0]}) has run {now - submitted:.0f} s, "
                f"past its deadline of {limit:.0f} s (a stopped or hung worker?): cancelled, "
                + ("submitted again" if attempt + 1 < LOST_AFTER else "its samples stored lost")
                + (f"; its worker {where} restarted" if restarted else "")
            )
            if attempt + 1 < LOST_AFTER:
                submit(ids, attempt + 1)
            else:
                reason = (
                    f"lost: its task passed its deadline ({limit:.0f} s) {LOST_AFTER} times "
                    "(a stopped or hung worker); re-run the sweep to run it again"
                )
                commit([lost_row(config, k, reason) for k in ids])
            if restarted:  # that took a while: collect what finished meanwhile first
                return

    last_row, next_report = time.monotonic(), 0.0
    try:
        while True:
            top_up()
            if not live:
                if not work.pending:
                    break
                idle()  # other drivers hold the remaining samples
                continue
            try:
                ready = [finished.get(timeout=CHECK_S)]
            except queue.Empty:
                ready = []
            while True:
                try:
                    ready.append(finished.get_nowait())
                except queue.Empty:
                    break
            for future in ready:
                entry = live.pop(future.key, None)
                if entry is None or entry[0] is not future:
                    continue
                outcome(future, entry[1], entry[2])
                future.release()
                last_row = time.monotonic()
            overdue()
            health.check()
            work.store.report_progress(work.driver, max_deadline())
            if time.monotonic() - last_row > STALL_REPORT_S and time.monotonic() > next_report:
                next_report = time.monotonic() + STALL_REPORT_S
                say(
                    f"no task has returned for {time.monotonic() - last_row:.0f} s: "
                    f"{len(live)} in flight on {health.workers} workers; each is cancelled "
                    f"and resubmitted past its deadline (now {max_deadline():.0f} s)"
                )
    finally:
        if live:  # interrupted: leave no work running on a shared cluster
            with contextlib.suppress(Exception):
                client.cancel([entry[0] for entry in live.values()])
    return health.seen


def _processing_on(client, key: str) -> str | None:
    """The address of the worker the scheduler has `key` on, if any."""
    try:
        for address, keys in client.processing().items():
            if key in keys:
                return address
    except Exception:
        return None
    return None


def _restart_worker(client, address: str) -> bool:
    """Restart a worker whose task hung (through its nanny: the process is killed, even if
    stopped, and a new one started), so that no other task queues behind it."""
    try:
        client.restart_workers([address], timeout=CLOSE_TIMEOUT_S, raise_for_error=False)
    except Exception:
        return False
    return True


class _ClusterHealth:
    """Counts the cluster's workers every `CHECK_S`: scales a local cluster back up, and
    raises SweepClusterError after `worker_timeout` s without any worker."""

    def __init__(self, client, worker_timeout: float, say=None):
        from distributed.deploy.spec import SpecCluster

        self.client, self.say = client, say
        cluster = getattr(client, "cluster", None)
        self.cluster = cluster if isinstance(cluster, SpecCluster) else None
        self.wanted = len(self.cluster.worker_spec) if self.cluster is not None else 0
        self.timeout = worker_timeout
        self.workers = 1  # for the number of tasks in flight: at least one
        self.seen = 0
        self.restarts = 0
        self._checked = self._restored = -math.inf
        self._none_since: float | None = None
        self._last_n = 0

    def _count(self) -> int:
        try:
            return len(self.client.nthreads())
        except Exception:  # the scheduler cannot be reached: no worker either
            return 0

    def wait_for_a_worker(self) -> None:
        deadline = time.monotonic() + self.timeout
        while not self.check(force=True):
            if time.monotonic() > deadline:
                raise SweepClusterError(
                    f"no Dask worker joined {self._where()} in {self.timeout:g} s "
                    "(--worker-timeout)"
                )
            time.sleep(CHECK_S)

    def _where(self) -> str:
        try:
            return str(self.client.scheduler.address)
        except Exception:
            return "the cluster"

    def check(self, force: bool = False) -> int:
        """The number of workers now (0 if none), looked up at most every CHECK_S."""
        now = time.monotonic()
        if not force and now - self._checked < CHECK_S:
            return self.workers
        self._checked = now
        n = self._count()
        self.seen = max(self.seen, n)
        if n < self._last_n and self.say is not None:
            self.say(
                f"the cluster has {n} of its {self.seen} workers now (one died, or stopped "
                "answering its heartbeat); its tasks run on the others"
                + (", and it is restarted" if self.cluster is not None else "")
            )
        if self.cluster is not None and n < self.wanted and now - self._restored > RESTORE_EVERY_S:
            self._restored = now
            self.restarts += 1
            with contextlib.suppress(Exception):
                self.cluster.sync(_restore_local_cluster, self.cluster, self.wanted)
        if n:
            self._none_since = None
        elif self._none_since is None:
            self._none_since = now
        elif now - self._none_since > self.timeout and not force:
            local = " (its local workers could not be restarted)" if self.cluster else ""
            raise SweepClusterError(
                f"the Dask cluster at {self._where()} has had no worker for "
                f"{self.timeout:g} s{local}; the finished samples are stored, re-run the "
                "command to resume"
            )
        self.workers = max(1, n)
        self._last_n = n
        return n


async def _restore_local_cluster(cluster, n: int) -> None:
    """Bring a local cluster back to `n` workers: drop the nannies that closed for good,
    and let SpecCluster start one for every name it has no worker for."""
    from distributed.core import Status

    gone = (Status.closed, Status.closing, Status.closing_gracefully, Status.failed)
    for name, nanny in list(cluster.workers.items()):
        if nanny.status in gone:
            cluster.worker_spec.pop(name, None)
    cluster.scale(n)
