"""The SQLite file of one sweep: its configuration, one row per sample, and who runs what.

Tables: `config` (key, value) holds the sweep's configuration; `samples` one
row per sample, with status `ok`, `failed` (the run diverged or raised: a
result) or `lost` (its Dask worker kept dying: no result, run again by the
next driver); `drivers` the running drivers and their heartbeats; `leases`
which samples each driver has claimed. The header carries
`PRAGMA application_id` (`APPLICATION_ID`) and `user_version` (`FORMAT`), so
that a sweep DB is recognised before anything is written: an SQLite file of
another application, or a sweep DB of another format, is refused untouched.

Re-running the same command skips the finished samples; a larger --samples
extends the sweep; any other difference in the configuration is refused with
the key that differs. Committed rows are durable (WAL, `synchronous=NORMAL`:
safe against a killed process; the last transactions may be lost only to an
OS crash or power cut).

Leases: a driver claims the samples it is about to run (`claim`), in a
transaction, and its rows release them (`put`). A lease holds while its
driver is alive: its heartbeat (`Heartbeat`, every `HEARTBEAT_S`) is younger
than `LEASE_TIMEOUT_S`, and, on this host, its process exists. So drivers on
one DB share the work, and the samples of a killed driver are taken over at
once on the same machine (its pid is gone), else after `LEASE_TIMEOUT_S`. A
row that is `ok` is never overwritten; if two drivers ever ran a sample (a
driver stalled past its lease), the first row stays.

Readers (`SweepStore(path, create=False)`) never write: `query_only`, and in a
directory they cannot write SQLite's URI `mode=ro`, or `immutable=1` where
`mode=ro` cannot create the `-shm` file that a WAL DB needs; immutable is exact
when no `-wal` file holds rows (else they say to copy both files).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import sqlite3
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

from fjr_drake.errors import SweepDBError, SweepStoreError, one_line
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.studies.sweep.config import (
    DEFAULT_ENGINE,
    FORMAT,
    STATUS_FAILED,
    STATUS_LOST,
    STATUS_OK,
    SweepConfig,
    config_differences,
    config_value,
    default_block,
)

__all__ = [
    "APPLICATION_ID",
    "HEARTBEAT_S",
    "LEASE_TIMEOUT_S",
    "Heartbeat",
    "SweepStore",
    "check_writable",
    "resume_options",
    "resume_stepper",
]

#: `PRAGMA application_id` of a sweep DB: "FJRS".
APPLICATION_ID = 0x464A5253
#: A driver renews its heartbeat this often (s) ...
HEARTBEAT_S = 5.0
#: ... and its leases lapse when the heartbeat is older than this (s).
LEASE_TIMEOUT_S = 60.0
#: How long a statement waits for another connection's write lock (s).
BUSY_TIMEOUT_S = 30.0
#: A driver's write waits for another process's lock LOCK_POLL_S at a time, saying after
#: the first wait which process holds it, and gives up after LOCK_WAIT_S with one line
#: naming it (a process stopped with SIGSTOP holds its lock for ever). A commit holds the
#: lock for milliseconds; 2 minutes is far beyond any healthy holder.
LOCK_POLL_S = 5.0
LOCK_WAIT_S = 120.0

_SCHEMA = (
    """CREATE TABLE IF NOT EXISTS config (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
)""",
    """CREATE TABLE IF NOT EXISTS samples (
    sample_id INTEGER PRIMARY KEY,
    seed INTEGER NOT NULL,
    controller TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed', 'lost')),
    error TEXT NOT NULL,
    params_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL,
    wall_s REAL NOT NULL,
    finished_utc TEXT NOT NULL,
    driver INTEGER NOT NULL
)""",
    """CREATE TABLE IF NOT EXISTS drivers (
    driver_id INTEGER PRIMARY KEY AUTOINCREMENT,
    host TEXT NOT NULL,
    pid INTEGER NOT NULL,
    started_utc TEXT NOT NULL,
    heartbeat REAL NOT NULL
)""",
    """CREATE TABLE IF NOT EXISTS leases (
    sample_id INTEGER PRIMARY KEY,
    driver_id INTEGER NOT NULL
)""",
)
#: Added without a format change (a reader of format 2 ignores it; a driver creates it):
#: when each driver last committed rows, and how long its peers wait before they take
#: over its leased samples without progress (`claim`).
_PROGRESS = """CREATE TABLE IF NOT EXISTS progress (
    driver_id INTEGER PRIMARY KEY,
    last_rows REAL NOT NULL,
    patience REAL NOT NULL
)"""
_TABLES = {"config", "samples", "drivers", "leases"}
#: Statuses that are a sample's result (`lost` is not).
_RESULTS = (STATUS_OK, STATUS_FAILED)


def _wal(path: Path) -> Path:
    return path.with_name(path.name + "-wal")


def _probe(path: Path) -> sqlite3.Connection | None:
    """A read-only connection to the sweep DB at `path`; None if there is no DB yet (no
    file, an empty file, or an SQLite file without any table). Raises SweepDBError for
    anything else; writes nothing."""
    if path.is_dir():
        raise SweepDBError(f"{path} is a directory, not a sweep DB file")
    if not path.exists() or path.stat().st_size == 0:
        return None
    conn = _connect_ro(path)
    try:
        app_id = conn.execute("PRAGMA application_id").fetchone()[0]
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        old_format = None
        if app_id != APPLICATION_ID and "config" in tables:
            with contextlib.suppress(sqlite3.Error):
                row = conn.execute("SELECT value FROM config WHERE key = 'format'").fetchone()
                old_format = row[0] if row else None
    except sqlite3.DatabaseError as exc:
        conn.close()
        raise SweepDBError(f"{path} is not a sweep DB ({one_line(exc)})") from None
    if app_id == APPLICATION_ID and version == FORMAT and _TABLES <= tables:
        return conn
    conn.close()
    if app_id == APPLICATION_ID or old_format is not None:
        found = version if app_id == APPLICATION_ID else old_format
        raise SweepDBError(
            f"{path} is a sweep DB of format {found}; this fjr_drake reads format {FORMAT} only. "
            "Run the sweep again into a new --db (the same options give the same samples), "
            "or read this one with the fjr_drake version that wrote it"
        )
    if not tables and app_id == 0:
        return None  # a blank SQLite file
    listed = ", ".join(sorted(tables)[:5]) or "none"
    raise SweepDBError(
        f"{path} is an SQLite file but not a sweep DB (its tables: {listed}); "
        "it was left untouched: give another --db"
    )


def _connect_ro(path: Path) -> sqlite3.Connection:
    """A connection that cannot write to the DB at `path`.

    In a directory it can write, `mode=rw` with `PRAGMA query_only` (a `mode=ro`
    connection would leave empty -wal and -shm files behind: it cannot delete
    them); in a read-only one `mode=ro` (it needs the -shm file of a WAL DB to
    exist) or else `immutable=1`, which reads the DB file alone: exact unless a
    -wal file holds rows."""
    uri = path.absolute().as_uri()
    writable_dir = os.access(path.parent, os.W_OK | os.X_OK)
    try:
        conn = sqlite3.connect(
            f"{uri}?mode={'rw' if writable_dir else 'ro'}", uri=True, timeout=BUSY_TIMEOUT_S
        )
        conn.execute("PRAGMA query_only = 1")
        conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
        return conn
    except sqlite3.DatabaseError as exc:
        if "not a database" in str(exc) or "malformed" in str(exc):
            raise SweepDBError(f"{path} is not a sweep DB ({one_line(exc)})") from None
        if writable_dir:
            raise SweepDBError(f"cannot read {path}: {one_line(exc)}") from None
    wal = _wal(path)
    if wal.exists() and wal.stat().st_size > 0:
        raise SweepDBError(
            f"cannot read {path}: its directory is read-only and {wal.name} holds rows that "
            f"are not in the DB file yet; copy {path.name} and {wal.name} to a writable "
            "directory and read the copy"
        )
    try:
        conn = sqlite3.connect(f"{uri}?immutable=1", uri=True)
        conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
    except sqlite3.DatabaseError as exc:
        raise SweepDBError(f"{path} is not a sweep DB ({one_line(exc)})") from None
    return conn


def check_writable(path: str | Path) -> bool:
    """Raise SweepDBError (one line) unless a sweep can be written at `path`: a new file in a
    directory that exists or can be made and can be written, or an existing sweep DB of
    this format that can be written. Creates nothing; returns whether the DB exists."""
    path = Path(path)
    conn = _probe(path)
    if conn is not None:
        conn.close()
    parent = path.parent
    for ancestor in (parent, *parent.parents):
        if ancestor.exists():
            if not ancestor.is_dir():
                raise SweepDBError(f"cannot create {path}: {ancestor} is a file, not a directory")
            if ancestor != parent and not os.access(ancestor, os.W_OK | os.X_OK):
                raise SweepDBError(
                    f"cannot create {path}: cannot create directories in {ancestor} (read-only)"
                )
            break
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        readers = (
            " `fjr sweep report` and `replay` can read it there; to run samples, copy it to "
            "a writable directory"
            if conn is not None
            else ""
        )
        raise SweepDBError(
            f"cannot write {path}: its directory {parent} is read-only (SQLite writes "
            f"{path.name}-wal and {path.name}-shm beside the DB).{readers}"
        )
    if path.exists() and not os.access(path, os.W_OK):
        raise SweepDBError(f"cannot write {path}: the file is read-only")
    return conn is not None


def _pid_alive(pid: int) -> bool:
    """Whether process `pid` of this host runs (a zombie, killed but not yet reaped, does
    not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no /proc (not Linux): trust kill(0)
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"


class SweepStore:
    """One sweep's SQLite file (see the module docstring).

    `create=True` (a driver): the DB is created if absent and opened for writing;
    `create=False` (report, replay): an existing sweep DB, read-only.
    """

    def __init__(self, path: str | Path, create: bool = True, _conn=None):
        self.path = Path(path)
        self.writable = create
        if _conn is not None:
            self._conn = _conn
            return
        if not create:
            conn = _probe(self.path)
            if conn is None:
                if not self.path.exists():
                    raise FileNotFoundError(f"sweep DB not found: {self.path}")
                raise SweepDBError(f"{self.path} is not a sweep DB (it holds no sweep)")
            self._conn = conn
            return
        new = not check_writable(self.path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._conn = sqlite3.connect(self.path, timeout=LOCK_POLL_S, isolation_level=None)
        except (OSError, sqlite3.Error) as exc:
            raise SweepDBError(f"cannot open {self.path} for writing: {one_line(exc)}") from None
        try:
            mode = self._conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            if mode != "wal":
                raise SweepDBError(f"{self.path}: SQLite refused WAL mode (got {mode!r})")
            self._conn.execute("PRAGMA synchronous=NORMAL")
            if new:
                self._initialise()
            if self._conn.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID:
                with self._transaction():
                    self._conn.execute(_PROGRESS)
            self._file = _identity(self.path)
        except sqlite3.Error as exc:
            self._conn.close()
            raise SweepStoreError(f"cannot initialise {self.path}: {one_line(exc)}") from None

    @classmethod
    def reader(cls, path: str | Path) -> SweepStore | None:
        """The sweep DB at `path` opened read-only, or None if there is none yet (no file,
        an empty file); SweepDBError for a file that is not a sweep DB of this format."""
        conn = _probe(Path(path))
        return None if conn is None else cls(path, create=False, _conn=conn)

    def _initialise(self) -> None:
        """Header and tables of a new DB, in one transaction (another driver may race us)."""
        with self._transaction():
            app_id = self._conn.execute("PRAGMA application_id").fetchone()[0]
            tables = self._conn.execute("SELECT name FROM sqlite_master WHERE type='table'")
            tables = {r[0] for r in tables}
            if app_id == APPLICATION_ID:
                return  # another driver made it meanwhile
            if tables:
                raise SweepDBError(f"{self.path} was changed by another program meanwhile")
            self._conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            self._conn.execute(f"PRAGMA user_version = {FORMAT}")
            for statement in _SCHEMA:
                self._conn.execute(statement)

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- config ------------------------------------------------------------ #

    def meta(self) -> dict[str, str]:
        with self._errors("read"):
            return dict(self._conn.execute("SELECT key, value FROM config"))

    def config(self) -> SweepConfig:
        meta = self.meta()
        if "config_json" not in meta:
            raise SweepDBError(f"{self.path} holds no sweep configuration yet")
        return SweepConfig.from_json(meta["config_json"])

    def check_config(self, config: SweepConfig) -> None:
        """Raise SweepDBError if the DB holds a sweep of another configuration."""
        meta = self.meta()
        if "config_json" in meta:
            self._check_same(SweepConfig.from_json(meta["config_json"]), config)

    def open_sweep(self, config: SweepConfig, samples: int) -> None:
        """Record `config` in a new DB, or check it against the DB's; extend N if larger."""
        with self._transaction():  # BEGIN IMMEDIATE: read and write under one lock
            meta = dict(self._conn.execute("SELECT key, value FROM config"))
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
                self._check_same(SweepConfig.from_json(meta["config_json"]), config)
                values = {"samples": str(max(samples, int(meta.get("samples", 0))))}
            self._conn.executemany(
                "INSERT OR REPLACE INTO config (key, value) VALUES (?, ?)", values.items()
            )

    def _check_same(self, stored: SweepConfig, new: SweepConfig) -> None:
        a, b = stored.identity(), new.identity()
        # Shallow keys first: a different --seed says so before the scenario's details.
        diffs = sorted(config_differences(a, b), key=lambda d: (d.count("."), d))
        if diffs:
            shown = "; ".join(
                f"{d} is {config_value(a, d)!r} in the DB but {config_value(b, d)!r} here"
                for d in diffs[:3]
            )
            more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
            raise SweepDBError(
                f"{self.path} holds a sweep with another configuration: {shown}{more}. "
                "Re-run with the DB's options to resume it, or use another --db."
            )

    # -- samples ----------------------------------------------------------- #

    def done_ids(self) -> set[int]:
        """Samples with a result (`ok` or `failed`; a `lost` sample is still to run)."""
        with self._errors("read"):
            return {
                r[0]
                for r in self._conn.execute(
                    "SELECT sample_id FROM samples WHERE status IN (?, ?)", _RESULTS
                )
            }

    def ids_with_status(self, status: str) -> set[int]:
        with self._errors("read"):
            return {
                r[0]
                for r in self._conn.execute(
                    "SELECT sample_id FROM samples WHERE status = ?", (status,)
                )
            }

    def put(self, rows: list[dict], driver: int = 0, replace_failed: frozenset = frozenset()):
        """Store rows in one transaction, committed on return, and release their leases.

        A row never overwrites an `ok` row; it overwrites a `failed` row only when its
        sample is in `replace_failed` (a `--retry-failed` run) and that row was stored by
        another driver; a `lost` row is overwritten by anything and overwrites only
        another `lost` row. Returns the rows stored.
        """
        now = _now()
        self._check_same_file()
        with self._transaction():
            ids = [r["sample_id"] for r in rows]
            old = {}
            for chunk in _chunks(ids):
                marks = ",".join("?" * len(chunk))
                old.update(
                    (sid, (status, drv))
                    for sid, status, drv in self._conn.execute(
                        "SELECT sample_id, status, driver FROM samples "
                        f"WHERE sample_id IN ({marks})",
                        chunk,
                    )
                )
            stored = []
            for r in rows:
                prev = old.get(r["sample_id"])
                if prev is not None:
                    status, by = prev
                    if status == STATUS_OK:
                        continue
                    if status == STATUS_FAILED and not (
                        r["sample_id"] in replace_failed
                        and by != driver
                        and r["status"] != STATUS_LOST
                    ):
                        continue
                stored.append(r)
            self._conn.executemany(
                "INSERT OR REPLACE INTO samples (sample_id, seed, controller, status, error, "
                "params_json, metrics_json, wall_s, finished_utc, driver) "
                "VALUES (?,?,?,?,?,?,?,?,?,?)",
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
                        driver,
                    )
                    for r in stored
                ],
            )
            self._conn.executemany(
                "DELETE FROM leases WHERE sample_id = ? AND driver_id = ?",
                [(k, driver) for k in ids],
            )
            self._conn.execute(
                "UPDATE progress SET last_rows = ? WHERE driver_id = ?", (time.time(), driver)
            )
        return stored

    def _check_same_file(self) -> None:
        """Raise SweepStoreError if the DB file was removed or replaced since it was opened
        (its directory deleted mid-sweep): rows written now would go to a file nobody sees."""
        if getattr(self, "_file", None) is not None and _identity(self.path) != self._file:
            raise SweepStoreError(
                f"{self.path} was removed or replaced while the sweep ran (its directory "
                "deleted?); rows would be written to a file that no longer has a name. The "
                "sweep stopped: restore the directory and re-run the command"
            )

    def report_progress(self, driver: int, patience: float) -> None:
        """How long (s) peers should wait for this driver's leased samples without rows
        before they take them over (written when it changes by more than 10 %)."""
        old = getattr(self, "_patience", None)
        if old is not None and abs(patience - old) <= 0.1 * old:
            return
        self._patience = patience
        with self._transaction():
            self._conn.execute(
                "UPDATE progress SET patience = ? WHERE driver_id = ?", (patience, driver)
            )

    def rows(self) -> list[dict]:
        """All rows, by sample_id; JSON nulls (non-finite metrics) read back as nan."""
        out = []
        with self._errors("read"):
            found = self._conn.execute(
                "SELECT sample_id, seed, controller, status, error, params_json, metrics_json, "
                "wall_s, driver FROM samples ORDER BY sample_id"
            ).fetchall()
        for sid, seed, ctrl, status, error, params, metrics, wall, driver in found:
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
                    driver=driver,
                )
            )
        return out

    # -- drivers and leases ------------------------------------------------ #

    def register_driver(self) -> int:
        """A new driver's id (its row in `drivers`, with a fresh heartbeat)."""
        with self._transaction():
            cur = self._conn.execute(
                "INSERT INTO drivers (host, pid, started_utc, heartbeat) VALUES (?, ?, ?, ?)",
                (socket.gethostname(), os.getpid(), _now(), time.time()),
            )
            driver = int(cur.lastrowid)
            self._conn.execute(
                "INSERT OR REPLACE INTO progress (driver_id, last_rows, patience) VALUES (?, ?, ?)",
                (driver, time.time(), LEASE_TIMEOUT_S),
            )
            return driver

    def unregister_driver(self, driver: int) -> None:
        """Release the driver's leases and remove it (a clean exit)."""
        with self._transaction():
            self._conn.execute("DELETE FROM leases WHERE driver_id = ?", (driver,))
            self._conn.execute("DELETE FROM drivers WHERE driver_id = ?", (driver,))
            self._conn.execute("DELETE FROM progress WHERE driver_id = ?", (driver,))

    def _stalled(self, me: int) -> set[int]:
        """Drivers (alive or not) that hold leases but have committed no row for longer
        than the patience they reported: their leased samples may be taken over."""
        now = time.time()
        return {
            did
            for did, last, patience in self._conn.execute(
                "SELECT driver_id, last_rows, patience FROM progress"
            )
            if did != me and now - last > patience
        }

    def _live_drivers(self, me: int) -> set[int]:
        host, now = socket.gethostname(), time.time()
        live = {me}
        for did, dhost, pid, beat in self._conn.execute(
            "SELECT driver_id, host, pid, heartbeat FROM drivers"
        ):
            if now - beat > LEASE_TIMEOUT_S:
                continue
            if dhost == host and not _pid_alive(pid):
                continue
            live.add(did)
        return live

    def claim(
        self,
        driver: int,
        pending: list[int],
        size: int,
        group=None,
        retry: frozenset = frozenset(),
    ) -> tuple[list[int], set[int]]:
        """Lease up to `size` samples of `pending` (in its order) to `driver`.

        A sample can be claimed when it has no row, a `lost` row, or (in `retry`) a
        `failed` row stored by another driver, and no live driver holds it. With
        `group` (a function of the id), the claimed ids share the first one's group
        (the batched engine's block). Returns (claimed, settled): `settled` are ids of
        `pending` that have a result and need no more work. Leases of dead drivers are
        dropped on the way.
        """
        with self._transaction():
            live = self._live_drivers(driver)
            dead = [
                d for (d,) in self._conn.execute("SELECT driver_id FROM drivers") if d not in live
            ]
            self._conn.executemany("DELETE FROM drivers WHERE driver_id = ?", [(d,) for d in dead])
            self._conn.executemany("DELETE FROM progress WHERE driver_id = ?", [(d,) for d in dead])
            live -= self._stalled(driver)  # alive, but without rows: its leases lapse
            held = {
                sid: did
                for sid, did in self._conn.execute("SELECT sample_id, driver_id FROM leases")
                if did in live
            }
            self._conn.execute(
                f"DELETE FROM leases WHERE driver_id NOT IN ({','.join('?' * len(live))})",
                tuple(live),
            )
            status = {
                sid: (st, by)
                for sid, st, by in self._conn.execute(
                    "SELECT sample_id, status, driver FROM samples"
                )
            }
            claimed: list[int] = []
            settled: set[int] = set()
            for k in pending:
                st = status.get(k)
                if st is not None and st[0] in _RESULTS:
                    if not (st[0] == STATUS_FAILED and k in retry and st[1] != driver):
                        settled.add(k)
                        continue
                if k in held:
                    continue
                if claimed and group is not None and group(k) != group(claimed[0]):
                    continue
                claimed.append(k)
                if len(claimed) >= size:
                    break
            self._conn.executemany(
                "INSERT OR REPLACE INTO leases (sample_id, driver_id) VALUES (?, ?)",
                [(k, driver) for k in claimed],
            )
        return claimed, settled

    def result_count(self, samples: int) -> int:
        """How many of the samples 0..samples-1 have a result."""
        with self._errors("read"):
            return self._conn.execute(
                "SELECT COUNT(*) FROM samples WHERE sample_id < ? AND status IN (?, ?)",
                (samples, *_RESULTS),
            ).fetchone()[0]

    # -- plumbing ---------------------------------------------------------- #

    @contextlib.contextmanager
    def _errors(self, what: str):
        try:
            yield
        except sqlite3.Error as exc:
            raise SweepStoreError(f"cannot {what} {self.path}: {one_line(exc)}") from None

    def _begin(self) -> None:
        """BEGIN IMMEDIATE, waiting for another process's lock at most LOCK_WAIT_S."""
        start = time.monotonic()
        said = False
        while True:
            try:
                self._conn.execute("BEGIN IMMEDIATE")
                return
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) and "busy" not in str(exc):
                    raise
            waited = time.monotonic() - start
            holders = lock_holders(self.path)
            if waited >= LOCK_WAIT_S:
                who = holders or "another process"
                raise SweepStoreError(
                    f"{self.path} has been locked for {waited:.0f} s by {who}"
                    "; resume or end that process (a stopped one: kill -CONT PID), then re-run "
                    "the command: the committed rows are kept"
                )
            if not said:
                said = True
                print(
                    f"fjr sweep: waiting for the lock on {self.path}, held by "
                    f"{holders or 'another process'} (at most {LOCK_WAIT_S:g} s)",
                    file=sys.stderr,
                    flush=True,
                )

    @contextlib.contextmanager
    def _transaction(self):
        with self._errors("write"):
            self._begin()
            try:
                yield
            except BaseException:
                self._conn.execute("ROLLBACK")
                raise
            self._conn.execute("COMMIT")


class Heartbeat:
    """Renews a driver's heartbeat every `HEARTBEAT_S` from a thread with its own connection,
    so that its leases hold however long a sample runs. A context manager."""

    def __init__(self, path: str | Path, driver: int):
        self.path, self.driver = Path(path), driver
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fjr-sweep-heartbeat", daemon=True)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=BUSY_TIMEOUT_S)

    def _run(self) -> None:
        conn = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        try:
            while not self._stop.wait(HEARTBEAT_S):
                # A missed beat is harmless (the lease lasts LEASE_TIMEOUT_S); try again.
                with contextlib.suppress(sqlite3.Error):
                    conn.execute(
                        "INSERT OR REPLACE INTO drivers (driver_id, host, pid, started_utc, "
                        "heartbeat) VALUES (?, ?, ?, COALESCE((SELECT started_utc FROM drivers "
                        "WHERE driver_id = ?), ?), ?)",
                        (
                            self.driver,
                            socket.gethostname(),
                            os.getpid(),
                            self.driver,
                            _now(),
                            time.time(),
                        ),
                    )
        finally:
            conn.close()


def _identity(path: Path) -> tuple[int, int] | None:
    """(device, inode) of the file at `path`; None if it has gone."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


def lock_holders(path: Path) -> str:
    """The processes that hold exclusive POSIX locks on the DB at `path` or its `-shm` file
    (Linux's /proc/locks: a writer's; readers hold shared ones), as "process PID (COMMAND,
    stopped)"; "" if none is known."""
    inodes = set()
    for p in (path, path.with_name(path.name + "-shm")):
        with contextlib.suppress(OSError):
            inodes.add(os.stat(p).st_ino)
    pids: set[int] = set()
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return ""
    for line in lines:
        parts = line.split()
        if "->" in parts or "WRITE" not in parts:  # a waiter, or a reader's shared lock
            continue
        try:
            pid, where = int(parts[4]), parts[5]
            inode = int(where.split(":")[2])
        except (IndexError, ValueError):
            continue
        if inode in inodes and pid != os.getpid():
            pids.add(pid)
    return ", ".join(_describe(pid) for pid in sorted(pids))


def _describe(pid: int) -> str:
    try:
        # one line whatever the holder's arguments hold (`python -c` with a script: newlines)
        arguments = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
        command = " ".join(arguments.decode().split())
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
    except OSError:
        return f"process {pid}"
    stopped = ", stopped" if state in ("T", "t") else ""
    return f"process {pid} ({command[:100]}{stopped})"


def _chunks(ids: list[int], size: int = 500):
    for i in range(0, len(ids), size):
        yield ids[i : i + size]


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def resume_stepper(db, engine: str, controller: str, scenario: Scenario | None = None) -> str:
    """The integrator a fused sweep command on `db` uses: for an existing fused sweep DB of
    `controller`, the one it was made with (so that a DB made before the default changed
    resumes, and replays, with its own), unless the base `scenario` names one in its
    `fused:` section; else "" (the scenario's, or the controller's choice)."""
    if engine != "fused" or not Path(db).is_file():
        return ""
    if scenario is not None and scenario.fused.method:
        return ""
    try:
        with SweepStore(db, create=False) as store:
            stored = store.config()
    except ValueError:
        return ""
    same = stored.engine == "fused" and stored.controller == controller
    return stored.stepper if same else ""


def resume_options(
    db, engine: str | None = None, block: int | None = None, scenario: Scenario | None = None
) -> tuple[str, int]:
    """The (engine, block) of a sweep command on `db`: as given; else, for an existing
    sweep DB, the ones it was made with (so the command that made it resumes it, from
    before or after the default engine changed); else the defaults: `DEFAULT_ENGINE`,
    or "drake" for a base `scenario` with a realism section (which only it models)."""
    stored = None
    if (engine is None or block is None) and Path(db).is_file():
        try:
            with SweepStore(db, create=False) as store:
                stored = store.config()
        except ValueError:
            stored = None  # not a sweep DB (yet): `run_sweep` says so, or creates it
    if engine is None and stored is not None:
        engine = stored.engine
    elif engine is None:
        realism = scenario is not None and scenario.realism.enabled
        engine = "drake" if realism else DEFAULT_ENGINE
    if block is None:
        block = stored.block if stored is not None and stored.engine == engine else None
        block = default_block(engine) if block is None else block
    return engine, block
