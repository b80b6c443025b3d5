"""The sweep's fault table, measured from outside (issue 21).

Each fault of the README's "Faults" section is injected into a small `fjr sweep` run as
a user would meet it (a killed or stopped worker, no compiler, a broken cache, a held
lock, a bad input, a deleted DB directory, ...). For each, the script records the
command's exit status, its wall time, the DB's rows by status and the lines the
package printed on stderr; then it runs the command a user would type next (the same
command to resume, or the corrected one) and checks whether the DB's rows are then
identical to those of an undisturbed run of the same samples (sample, seed, status,
error, parameters and metrics: `tests/studies/sweep_common.row_identity`; the wall
time is left out). A fault whose command already completes its sweep needs no next
command: its own rows are compared.

    nice python scripts/fault_table.py --out out/faults
    nice python scripts/fault_table.py --out out/faults --only worker_killed,no_compiler

Writes `fault_table.md` and `fault_table.json` in `--out`, the logs of every command in
`--out/logs`, and works in `--out/work` (DBs, scenario files, copies of the cache).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "studies"))  # the sweep tests' helpers

from sweep_common import identities, local_workers, row_count, statuses  # noqa: E402

#: A command still running after this long is a hang: it is killed and reported as such
#: (the longest expected wait is the lock's 120 s, `studies.sweep.store.LOCK_WAIT_S`).
TIMEOUT_S = 600.0
#: Rows to wait for before a fault is injected mid-sweep: the workers have started and
#: committed a few tasks, and most of the sweep is still to run.
ROWS_BEFORE_FAULT = 4
#: Samples per task in the mid-sweep faults: 20 tasks of 40 samples, so that a fault
#: lands while tasks are in flight (the adaptive size puts 40 samples in a few tasks).
MID_SWEEP_CHUNK = 2
#: Rows of the DB before the lock is taken (the stopped "driver" holds a sweep in progress).
ROWS_BEFORE_LOCK = 10
#: The huge input: entries in trajectory.qf (about 50 MB of YAML, 50 times the 1 MiB limit).
HUGE_ENTRIES = 10_000_000
ACROBOT = ROOT / "scenarios" / "acrobot_flexible.yaml"


@dataclass
class Run:
    """One command: what was typed, its exit status (None: hung, killed), wall time, output."""

    args: list[str]
    rc: int | None
    wall_s: float
    said: list[str]  # the package's own lines on stderr
    rows: dict[str, int] | None
    landed: bool = True
    others: int = 0  # other stderr lines (Dask's log, tracebacks)


@dataclass
class Row:
    fault: str
    injected: str
    first: Run
    then: Run | None = None
    identical: str = ""
    notes: list[str] = field(default_factory=list)


class Bench:
    """Runs `fjr sweep` commands in the working folder with a given cache and environment."""

    def __init__(self, out: Path, samples: int, workers: int):
        self.out, self.samples, self.workers = out, samples, workers
        self.work, self.logs = out / "work", out / "logs"
        for folder in (self.work, self.logs):
            folder.mkdir(parents=True, exist_ok=True)
        self.cache = out / "cache"  # warmed by the undisturbed runs
        self.cache.mkdir(mode=0o700, exist_ok=True)
        self._count = 0
        self.references: dict[str, dict] = {}

    def base(self, db: Path, *extra: str, samples: int | None = None) -> list[str]:
        n = self.samples if samples is None else samples
        return ["sweep", "--samples", str(n), "--workers", str(self.workers), "--db", str(db),
                "--no-progress", *extra]  # fmt: skip

    def env(self, **changes: str) -> dict:
        env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
        env["FJR_CACHE_DIR"] = str(self.cache)
        env.update(changes)
        return env

    def run(
        self,
        args: list[str],
        db: Path,
        env: dict | None = None,
        inject: Callable[[subprocess.Popen], bool] | None = None,
    ) -> Run:
        """Run `fjr ARGS` in a session of its own; `inject(proc)` runs while it does and says
        whether the fault landed (while the command was still running)."""
        self._count += 1
        log = self.logs / f"{self._count:02d}"
        print(f"[{self._count:02d}] fjr {' '.join(args)}", flush=True)
        start = time.monotonic()
        with open(log.with_suffix(".out"), "w") as out, open(log.with_suffix(".err"), "w") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "fjr_drake.cli", *args],
                cwd=self.work,
                env=env or self.env(),
                stdout=out,
                stderr=err,
                start_new_session=True,
            )
            landed = inject(proc) if inject else True
            try:
                rc = proc.wait(timeout=max(1.0, TIMEOUT_S - (time.monotonic() - start)))
            except subprocess.TimeoutExpired:
                rc = None
            wall = time.monotonic() - start
            try:  # what is left of its session (a stopped worker, a hung one)
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            proc.wait()
        lines = [line for line in log.with_suffix(".err").read_text().splitlines() if line]
        said = [line for line in lines if line.startswith(("fjr", "designing", "design done"))]
        print(f"     exit {rc}, {wall:.1f} s; {' / '.join(said)[:300]}", flush=True)
        return Run(args, rc, wall, said, db_rows(db), landed, len(lines) - len(said))

    def reference(self, name: str, scenario: Path | None = None) -> dict:
        """The rows of an undisturbed run of the same samples (run once, in the warm cache:
        a 2-sample run in this process fills it first)."""
        if name not in self.references:
            db = self.work / f"undisturbed_{name}.db"
            extra = ("--scenario", str(scenario)) if scenario else ()
            warm = self.work / f"warm_{name}.db"  # compiles and designs into the cache first,
            self.run([*self.base(warm, *extra, samples=2), "--workers", "0"], warm)  # untimed
            done = self.run(self.base(db, *extra), db)
            assert done.rc == 0, f"the undisturbed run failed: {done.said}"
            self.references[name] = {"run": done, "rows": identities(db)}
        return self.references[name]

    def compare(self, db: Path, name: str = "default") -> str:
        if not db.exists():
            return "no DB"
        want, got = self.reference(name)["rows"], identities(db)
        if got == want:
            return f"yes ({len(got)} of {len(want)})"
        missing = sorted(set(want) - set(got))
        differ = [k for k in want if k in got and got[k] != want[k]]
        return f"no: {len(missing)} missing, {len(differ)} differ (samples {differ[:5]})"

    def file(self, name: str, text: str) -> Path:
        path = self.work / name
        path.write_text(text)
        return path

    def cache_copy(self, name: str) -> Path:
        copy = self.out / f"cache-{name}"
        if copy.exists():
            shutil.rmtree(copy)
        shutil.copytree(self.cache, copy)
        return copy


def db_rows(db: Path) -> dict[str, int] | None:
    if not db.exists():
        return None
    try:
        return statuses(db)
    except Exception:  # a DB without tables (refused before it was opened)
        return {}


def after_rows(db: Path, n: int, action: Callable[[subprocess.Popen], object]):
    """An injector: once the DB holds `n` rows, `action(proc)`; False if the command ended
    (or had no rows after a minute) before that."""

    def inject(proc: subprocess.Popen) -> bool:
        deadline = time.monotonic() + 120
        while row_count(db) < n:
            if proc.poll() is not None or time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        if proc.poll() is not None:
            return False
        return action(proc) is not False

    return inject


def on_one_worker(sig: signal.Signals):
    def action(proc: subprocess.Popen) -> bool:
        workers = local_workers(proc.pid)
        if not workers:
            return False
        os.kill(workers[0].pid, sig)
        return True

    return action


# --------------------------------------------------------------------------- #
# The faults: each returns its row
# --------------------------------------------------------------------------- #


def resume_if_needed(bench: Bench, row: Row, db: Path, args: list[str], name="default") -> Row:
    """The next command: the same one again unless the first completed its sweep."""
    if row.first.rc != 0 or row_count(db) < bench.samples:
        row.then = bench.run(args, db)
    row.identical = bench.compare(db, name)
    return row


def mid_sweep(bench: Bench, name: str, text: str, sig: signal.Signals) -> Row:
    db = bench.work / f"{name}.db"
    args = bench.base(db, "--chunk-size", str(MID_SWEEP_CHUNK))
    first = bench.run(args, db, inject=after_rows(db, ROWS_BEFORE_FAULT, on_one_worker(sig)))
    return resume_if_needed(bench, Row(name, text, first), db, args)


def worker_killed(bench: Bench) -> Row:
    return mid_sweep(bench, "worker_killed", "`kill -9` of one worker", signal.SIGKILL)


def worker_stopped(bench: Bench) -> Row:
    text = "`kill -STOP` of one worker, left stopped"
    return mid_sweep(bench, "worker_stopped", text, signal.SIGSTOP)


def no_compiler(bench: Bench) -> Row:
    db = bench.work / "no_compiler.db"
    bin_dir = bench.work / "bin-without-cc"
    bin_dir.mkdir(exist_ok=True)
    if not (bin_dir / "python").exists():
        (bin_dir / "python").symlink_to(sys.executable)
    fresh = bench.out / "cache-no-compiler"
    shutil.rmtree(fresh, ignore_errors=True)
    env = bench.env(PATH=str(bin_dir), CC=str(bench.work / "no-cc"), FJR_CACHE_DIR=str(fresh))
    args = bench.base(db)
    row = Row("no_compiler", "PATH without cc/gcc, `CC` pointing nowhere, an empty cache",
              bench.run(args, db, env))  # fmt: skip
    row.then = bench.run(args, db, bench.env(FJR_CACHE_DIR=str(fresh)))  # the compiler back
    row.notes.append("next: the compiler back, the same (still cold) cache")
    row.identical = bench.compare(db)
    return row


def cache_unusable(bench: Bench) -> Row:
    db = bench.work / "cache_unusable.db"
    afile = bench.file("a-regular-file", "not a directory\n")
    args = bench.base(db)
    row = Row("cache_unusable", "`FJR_CACHE_DIR` under a regular file",
              bench.run(args, db, bench.env(FJR_CACHE_DIR=str(afile / "cache"))))  # fmt: skip
    row.then = bench.run(args, db)  # FJR_CACHE_DIR a usable directory
    row.identical = bench.compare(db)
    return row


def broken_libraries(bench: Bench, name: str, text: str, cut: Callable[[bytes], bytes]) -> Row:
    bench.reference("default")  # warms the cache
    cache = bench.cache_copy(name)
    libs = sorted(cache.glob("fjr_stepper_*.so"))
    for lib in libs:
        lib.write_bytes(cut(lib.read_bytes()))
    db = bench.work / f"{name}.db"
    first = bench.run(bench.base(db), db, bench.env(FJR_CACHE_DIR=str(cache)))
    row = Row(name, f"{text} (in a copy of the warm cache: {len(libs)} file(s))", first)
    row.identical = bench.compare(db)
    return row


def library_truncated(bench: Bench) -> Row:
    return broken_libraries(
        bench, "library_truncated", "each cached stepper cut to half", lambda b: b[: len(b) // 2]
    )


def library_empty(bench: Bench) -> Row:
    return broken_libraries(bench, "library_empty", "each cached stepper emptied", lambda b: b"")


def broken_design(bench: Bench, name: str, text: str, change: Callable[[str], str]) -> Row:
    bench.reference("acrobot", ACROBOT)  # computes and caches its design
    cache = bench.cache_copy(name)
    designs = sorted((cache / "designs").glob("arm_*.json"))
    for path in designs:
        path.write_text(change(path.read_text()))
    db = bench.work / f"{name}.db"
    first = bench.run(bench.base(db, "--scenario", str(ACROBOT)), db,
                      bench.env(FJR_CACHE_DIR=str(cache)))  # fmt: skip
    row = Row(name, f"{text}, the Acrobot's scenario ({len(designs)} file(s))", first)
    row.identical = bench.compare(db, "acrobot")
    return row


def tamper(text: str) -> str:
    data = json.loads(text)
    data["P"] = (np.array(data["P"]) * 10).tolist()
    return json.dumps(data)


def design_truncated(bench: Bench) -> Row:
    return broken_design(
        bench, "design_truncated", "the cached `designs/arm_*.json` cut to half",
        lambda t: t[: len(t) // 2],
    )  # fmt: skip


def design_tampered(bench: Bench) -> Row:
    text = "the cached `designs/arm_*.json` with P x 10 (valid JSON)"
    return broken_design(bench, "design_tampered", text, tamper)


LOCK_HOLDER = """\
import os, signal, sqlite3, sys
c = sqlite3.connect(sys.argv[1], isolation_level=None)
c.execute('BEGIN IMMEDIATE')
print('locked', flush=True)
os.kill(os.getpid(), signal.SIGSTOP)
"""


def lock_held(bench: Bench) -> Row:
    db = bench.work / "lock_held.db"
    setup = bench.run(bench.base(db, samples=ROWS_BEFORE_LOCK), db)
    assert setup.rc == 0, setup.said
    holder = subprocess.Popen(
        [sys.executable, "-c", LOCK_HOLDER, str(db)], stdout=subprocess.PIPE, cwd=bench.work
    )
    try:
        assert holder.stdout.readline().strip() == b"locked"
        args = bench.base(db)
        row = Row("lock_held", f"a process holding the DB's write lock, stopped (`kill -STOP`); "
                  f"the DB holds {ROWS_BEFORE_LOCK} rows", bench.run(args, db))  # fmt: skip
    finally:
        holder.kill()
        holder.wait(timeout=30)
        holder.stdout.close()
    row.then = bench.run(args, db)
    row.notes.append("next: the holder gone")
    row.identical = bench.compare(db)
    return row


def bad_scenario(bench: Bench, name: str, text: str, bad: str, fixed: str = "") -> Row:
    """A --scenario file with `bad` in it; the next command: the file with `fixed` instead,
    into a new --db where the message asks for one."""
    db = bench.work / f"{name}.db"
    path = bench.file(f"{name}.yaml", f"name: {name}\n{bad}")
    row = Row(name, text, bench.run(bench.base(db, "--scenario", str(path)), db))
    path.write_text(f"name: {name}\n{fixed}")
    if db.exists():
        db = db.with_name(f"{name}_fixed.db")
        row.notes.append("next: into a new --db, as the message says")
    row.then = bench.run(bench.base(db, "--scenario", str(path)), db)
    row.identical = bench.compare(db)
    return row


def budget_halt(bench: Bench) -> Row:
    return bad_scenario(bench, "budget_halt", "every fused batch halted by its budget "
                        "(`max_wall_s: 1.0e-6`)", "max_wall_s: 1.0e-6\n")  # fmt: skip


INVALID = {
    "divergence_bound_nan": "divergence_bound: .nan\n",
    "divergence_bound_negative": "divergence_bound: -1\n",
    "max_wall_s_negative": "max_wall_s: -1\n",
    "max_wall_s_nan": "max_wall_s: .nan\n",
    "accuracy_nan": "simulator: {accuracy: .nan}\n",
    "max_step_size_negative": "simulator: {max_step_size: -0.001}\n",
    "integration_scheme_bogus": "simulator: {integration_scheme: bogus}\n",
    "design_file_missing": "design: {file: /nonexistent.json}\n",
}


def invalid(name: str):
    def fault(bench: Bench) -> Row:
        return bad_scenario(bench, name, f"`{INVALID[name].strip()}` in --scenario", INVALID[name])

    return fault


def huge_input(bench: Bench) -> Row:
    db = bench.work / "huge_input.db"
    path = bench.work / "huge.yaml"
    with open(path, "w") as f:
        f.write("name: huge\ntrajectory:\n  qf: [")
        f.write("0.0, " * (HUGE_ENTRIES - 1) + "0.0]\n")
    size = path.stat().st_size / 1e6
    row = Row("huge_input", f"a {size:.0f} MB --scenario ({HUGE_ENTRIES:.0e} entries in `qf`)",
              bench.run(bench.base(db, "--scenario", str(path)), db))  # fmt: skip
    path.write_text("name: huge\n")
    row.then = bench.run(bench.base(db, "--scenario", str(path)), db)
    row.identical = bench.compare(db)
    return row


def db_dir_deleted(bench: Bench) -> Row:
    folder = bench.work / "deleted"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    db = folder / "s.db"
    args = bench.base(db, "--chunk-size", str(MID_SWEEP_CHUNK))
    first = bench.run(args, db, inject=after_rows(db, ROWS_BEFORE_FAULT,
                                                  lambda _: shutil.rmtree(folder)))  # fmt: skip
    row = Row("db_dir_deleted", "the DB's directory deleted (`rm -r`) mid-sweep", first)
    folder.mkdir(exist_ok=True)
    row.then = bench.run(args, db)
    row.notes.append("next: the directory made again")
    row.identical = bench.compare(db)
    return row


FAULTS: dict[str, Callable[[Bench], Row]] = {
    "worker_killed": worker_killed,
    "worker_stopped": worker_stopped,
    "no_compiler": no_compiler,
    "cache_unusable": cache_unusable,
    "library_truncated": library_truncated,
    "library_empty": library_empty,
    "design_truncated": design_truncated,
    "design_tampered": design_tampered,
    "lock_held": lock_held,
    "budget_halt": budget_halt,
    **{name: invalid(name) for name in INVALID},
    "huge_input": huge_input,
    "db_dir_deleted": db_dir_deleted,
}


# --------------------------------------------------------------------------- #
# The table
# --------------------------------------------------------------------------- #


def _rows_text(rows: dict[str, int] | None) -> str:
    if rows is None:
        return "no DB"
    return ", ".join(f"{k} {v}" for k, v in sorted(rows.items())) or "DB, no row"


def _short(text: str, bench: Bench) -> str:
    """Paths in the working folder as the user's relative ones; `|` escaped for Markdown."""
    text = text.replace(f"{bench.work}/", "").replace(str(bench.out), "OUT")
    return text.replace(f"{ROOT}/", "").replace("|", "\\|")


def _command(run: Run, bench: Bench) -> str:
    """The command as BASE plus what it adds (`bench.base`'s arguments end --no-progress)."""
    extra = run.args[run.args.index("--no-progress") + 1 :]
    samples = run.args[run.args.index("--samples") + 1]
    text = "BASE" if samples == str(bench.samples) else f"BASE (--samples {samples})"
    return "`" + _short(" ".join([text, *extra]), bench) + "`"


def _said(run: Run, bench: Bench) -> str:
    text = _short(" / ".join(run.said), bench)
    text = (text[:360] + " ...") if len(text) > 360 else text or "(nothing)"
    lines = f"{run.others} line{'s' if run.others != 1 else ''}"
    return text + (f" (and {lines} of Dask's log)" if run.others else "")


def _exit(run: Run) -> str:
    return "hung (killed)" if run.rc is None else str(run.rc)


def table(rows: list[Row], bench: Bench, conditions: str) -> str:
    lines = [
        f"Measured with `scripts/fault_table.py` ({conditions}). BASE = `fjr sweep --samples "
        f"{bench.samples} --workers {bench.workers} --db D --no-progress` (the default scenario, "
        "seed 0, +-20 %, the fused engine), each into a new DB D; times are whole commands, "
        f"start-up included. Mid-sweep faults are injected once the DB holds {ROWS_BEFORE_FAULT} "
        f"rows, with tasks of {MID_SWEEP_CHUNK} samples so that most of the sweep is still in "
        "flight. A next command follows where the first did not complete the sweep; the last "
        "column compares every row (sample, seed, status, error, parameters, metrics) with "
        "the undisturbed run's.",
        "",
        "| fault | command | exit | time | rows | what it printed | next command: exit, time, rows "
        "| rows = undisturbed run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, ref in bench.references.items():
        run = ref["run"]
        lines.append(
            f"| none (undisturbed, {name} scenario) | {_command(run, bench)} | {_exit(run)} "
            f"| {run.wall_s:.1f} s | {_rows_text(run.rows)} | {_said(run, bench)} | - "
            "| (the reference) |"
        )
    for row in rows:
        first = row.first
        landed = "" if first.landed else " (the fault did not land: the sweep ended first)"
        then = "none needed"
        if row.then is not None:
            then = (
                f"{_command(row.then, bench)}: {_exit(row.then)}, {row.then.wall_s:.1f} s, "
                f"{_rows_text(row.then.rows)}"
            )
        notes = f"; {'; '.join(row.notes)}" if row.notes else ""
        lines.append(
            f"| {row.injected}{landed} | {_command(first, bench)} | {_exit(first)} "
            f"| {first.wall_s:.1f} s | {_rows_text(first.rows)} | {_said(first, bench)} "
            f"| {then}{notes} | {row.identical} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder of the table and logs")
    parser.add_argument("--samples", type=int, default=40, help="samples of each sweep")
    parser.add_argument("--workers", type=int, default=2, help="local workers of each sweep")
    parser.add_argument("--only", default="", help=f"comma-separated subset of {list(FAULTS)}")
    parser.add_argument("--conditions", default="", help="the load etc., for the table's text")
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(FAULTS)
    unknown = sorted(set(names) - set(FAULTS))
    if unknown:
        parser.error(f"--only: unknown faults {unknown}; choose from {list(FAULTS)}")
    bench = Bench(args.out, args.samples, args.workers)
    load = os.getloadavg()[0]
    bench.reference("default")
    rows = [FAULTS[name](bench) for name in names]
    conditions = args.conditions or (
        f"load {load:.0f} to {os.getloadavg()[0]:.0f} on {os.cpu_count()} cores, under nice"
    )
    text = table(rows, bench, conditions)
    (args.out / "fault_table.md").write_text(text)
    records = [asdict(r) for r in rows]
    (args.out / "fault_table.json").write_text(json.dumps(records, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
