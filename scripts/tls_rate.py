"""What TLS costs a sweep, in samples per second (issue 24), measured side by side.

Two kinds of cluster, each with and without TLS, on this machine:

- `local`: the cluster `fjr sweep --workers W` starts itself (TLS with the run's own
  certificates) against the same command with `--insecure`; the rate `fjr sweep` prints
  includes starting that cluster.
- `recipe`: the README's "Several machines" recipe on loopback: the certificates made by
  the README's own `openssl` commands (read from the README), `dask scheduler --protocol
  tls` and W `dask worker tls://...` processes with them, `fjr sweep --scheduler tls://...`
  with the three `--tls-*` flags; against a plain `dask scheduler` and W plain workers on
  `tcp://127.0.0.1` (accepted without `--insecure` on loopback). The two clusters are
  started once and warmed by one short sweep each, so the rate is the running cluster's.
  Changed from the recipe: `--host 127.0.0.1` and a free port (`--port 0`, read back from
  `--scheduler-file`) instead of 8786, which another user of the machine may hold.

Every sweep draws the same samples (same seed, a new DB each time) on W workers; the
rounds are interleaved (TLS first in rounds 0 and 2, plain first in round 1), and the
medians over the rounds and the per-round ratios are printed and written as JSON.

    nice python scripts/tls_rate.py --out out/tls --samples 1000 --workers 2 --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "studies"))  # the sweep tests' helpers

from sweep_common import dask_command, stop_processes  # noqa: E402

#: The flags of the recipe's certificates (README, "Several machines").
TLS = ["--tls-ca-file", "ca.pem", "--tls-cert", "node.pem", "--tls-key", "node.key"]
#: Samples of the sweep that warms a recipe cluster's workers (their first task imports
#: the package and loads the compiled stepper).
WARM_SAMPLES = 20


def readme_certificate_commands() -> list[str]:
    """The README's commands that make the CA and the node certificate (its first bash
    block after "### Several machines", without the line that makes and enters ~/fjr-tls)."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("### Several machines") :]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip() and "fjr-tls" not in line]


class Clusters:
    def __init__(self, folder: Path, workers: int, env: dict):
        self.folder, self.workers, self.env, self.procs = folder, workers, env, []

    def _start(self, *args: str) -> None:
        log = open(self.folder / f"dask{len(self.procs)}.log", "w")
        proc = subprocess.Popen(dask_command(*args), cwd=self.folder, stdout=log, stderr=log,
                                env=self.env, start_new_session=True)  # fmt: skip
        self.procs.append((proc, log))

    def start(self, name: str, tls: bool) -> str:
        info = self.folder / f"{name}.json"
        security = ["--protocol", "tls", *TLS] if tls else []
        self._start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                    "--scheduler-file", str(info), *security)  # fmt: skip
        deadline = time.monotonic() + 120
        while not (info.exists() and info.read_text().strip()):
            if time.monotonic() > deadline:
                raise RuntimeError(f"dask scheduler {name} did not start ({self.folder})")
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        for _ in range(self.workers):
            self._start("worker", address, "--nthreads", "1", "--host", "127.0.0.1",
                        "--no-dashboard", *(TLS if tls else []))  # fmt: skip
        return address

    def close(self) -> None:
        stop_processes(self.procs)


def sweep(folder: Path, env: dict, db: str, samples: int, where: list[str]) -> dict:
    args = ["sweep", "--samples", str(samples), "--db", db, "--no-progress", *where]
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "fjr_drake.cli", *args], cwd=folder, env=env,
                          capture_output=True, text=True)  # fmt: skip
    wall = time.monotonic() - start
    if done.returncode != 0:
        raise RuntimeError(f"fjr {' '.join(args)}: exit {done.returncode}: {done.stderr[-2000:]}")
    m = re.search(r"samples run \(\d+ failed runs\) in ([\d.]+) s, ([\d.]+) samples/s", done.stdout)
    record = {"args": args, "command_s": wall, "sweep_s": float(m[1]), "rate": float(m[2])}
    print(f"  {' '.join(where)[:60]}: {record['rate']:.1f} samples/s, sweep {m[1]} s, "
          f"command {wall:.1f} s", flush=True)  # fmt: skip
    return record


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder of the results and logs")
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--kinds", default="local,recipe", help="local, recipe or both")
    args = parser.parse_args(argv)
    kinds = [k for k in args.kinds.split(",") if k]
    folder = args.out
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)  # the recipe's private directory: it holds the keys
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    for line in readme_certificate_commands():
        subprocess.run(line, shell=True, check=True, cwd=folder, capture_output=True)
    where = {}
    if "local" in kinds:
        w = ["--workers", str(args.workers)]
        where["local"] = {"tls": w, "plain": [*w, "--insecure"]}
    clusters = Clusters(folder, args.workers, env)
    results: dict = {k: {"tls": [], "plain": []} for k in kinds}
    loads = [os.getloadavg()[0]]
    try:
        if "recipe" in kinds:
            where["recipe"] = {
                "tls": ["--scheduler", clusters.start("tls", True), *TLS],
                "plain": ["--scheduler", clusters.start("plain", False)],
            }
            for mode in ("tls", "plain"):  # the workers' first task imports the package
                sweep(folder, env, f"warm_{mode}.db", WARM_SAMPLES, where["recipe"][mode])
        for r in range(args.rounds):
            order = ("tls", "plain") if r % 2 == 0 else ("plain", "tls")
            print(f"round {r} (load {os.getloadavg()[0]:.1f})", flush=True)
            for kind in kinds:
                for mode in order:
                    db = f"{kind}_{mode}_{r}.db"
                    results[kind][mode].append(
                        sweep(folder, env, db, args.samples, where[kind][mode])
                    )
            loads.append(os.getloadavg()[0])
    finally:
        clusters.close()
    summary = {"samples": args.samples, "workers": args.workers, "rounds": args.rounds,
               "load": [min(loads), max(loads)], "cpus": os.cpu_count()}  # fmt: skip
    for kind in kinds:
        tls, plain = results[kind]["tls"], results[kind]["plain"]
        summary[kind] = {
            "tls_rate": statistics.median(x["rate"] for x in tls),
            "plain_rate": statistics.median(x["rate"] for x in plain),
            "rate_ratios": [a["rate"] / b["rate"] for a, b in zip(tls, plain, strict=True)],
            "tls_command_s": statistics.median(x["command_s"] for x in tls),
            "plain_command_s": statistics.median(x["command_s"] for x in plain),
            "runs": results[kind],
        }
        s = summary[kind]
        s["median_rate_ratio"] = statistics.median(s["rate_ratios"])
        print(f"{kind}: TLS {s['tls_rate']:.1f} samples/s, plain {s['plain_rate']:.1f} "
              f"(median ratio {s['median_rate_ratio']:.2f}, per round "
              f"{', '.join(f'{x:.2f}' for x in s['rate_ratios'])}); whole command "
              f"{s['tls_command_s']:.1f} s against {s['plain_command_s']:.1f} s")  # fmt: skip
    print(f"load {min(loads):.1f} to {max(loads):.1f} on {os.cpu_count()} cores")
    (folder / "tls_rate.json").write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
