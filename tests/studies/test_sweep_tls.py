"""Sweeps that let no one in: a client without the run's credentials cannot run code on a
sweep's cluster, local or remote (TLS); plain remote addresses are refused."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
from sweep_common import dask_command, stop_processes

from fjr_drake.cli import main
from fjr_drake.studies.sweep import driver

pytestmark = pytest.mark.dask

ROOT = Path(__file__).resolve().parents[2]
PROBE_TIMEOUT = "5s"


def _probe(address: str, security=None) -> str | None:
    """What another process on this machine gets when it connects a plain Dask client to
    `address` and asks every worker for its pid: None if refused, else the answer."""
    from distributed import Client

    try:
        with Client(address, timeout=PROBE_TIMEOUT, security=security) as client:
            return repr(client.run(os.getpid))
    except Exception:
        return None


def _addresses(client) -> list[str]:
    """Every address the cluster listens on: the scheduler, each worker and its nanny."""
    info = client.scheduler_info()
    found = [client.scheduler.address]
    for address, worker in info["workers"].items():
        found.append(address)
        if worker.get("nanny"):
            found.append(worker["nanny"])
    return found


def _as(address: str, scheme: str) -> str:
    return scheme + "://" + address.split("://", 1)[1]


def test_the_local_cluster_refuses_a_client_without_the_runs_credentials():
    """The issue's probe: a plain client (and one with TLS certificates of its own) on each
    of the cluster's ports runs nothing; the sweep's own client does."""
    from distributed.security import Security

    with driver.dask_client(workers=2) as client:
        assert client.scheduler.address.startswith("tls://127.0.0.1:")
        assert len(client.run(os.getpid)) == 2  # the run's credentials work
        addresses = _addresses(client)
        assert len(addresses) == 5  # scheduler, 2 workers, 2 nannies
        stranger = Security.temporary()  # valid certificates, from another CA
        for address in addresses:
            assert _probe(_as(address, "tcp")) is None, f"{address} ran a plain client's code"
            assert _probe(_as(address, "tls"), stranger) is None, f"{address} let a stranger in"


def test_the_probe_does_get_into_an_insecure_cluster():
    """The control: the same probe runs code in a cluster made with --insecure (so the test
    above would fail if the cluster were not authenticated)."""
    with driver.dask_client(workers=1, access=driver.ClusterAccess(insecure=True)) as client:
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert _probe(client.scheduler.address) is not None


@pytest.mark.parametrize("address", ["tcp://192.0.2.7:8786", "tcp://build-node:8786"])
def test_a_plain_remote_scheduler_is_refused_without_insecure(
    tmp_path, capsys, monkeypatch, address
):
    """Refused before any connection is tried (192.0.2.0/24 is a documentation range)."""

    def no_connection(scheduler):
        raise AssertionError(f"tried to reach {scheduler}")

    monkeypatch.setattr(driver, "_reachable", no_connection)
    db = tmp_path / "s.db"
    assert main(["sweep", "--samples", "2", "--db", str(db), "--scheduler", address]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"refusing --scheduler {address}" in err and "tls://" in err
    assert "--insecure" in err and not db.exists()


def test_a_tls_scheduler_without_certificates_is_refused(tmp_path, capsys):
    db = tmp_path / "s.db"
    args = ["sweep", "--samples", "2", "--db", str(db), "--scheduler", "tls://127.0.0.1:1"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "needs the cluster's CA certificate" in err and "--tls-ca-file" in err
    assert not db.exists()


# The README's recipe ("Several machines"), as written, with the host 127.0.0.1.
CERTIFICATES = [
    'openssl req -x509 -newkey rsa:2048 -nodes -days 365 -subj "/CN=fjr sweep CA" '
    "-keyout ca.key -out ca.pem",
    'openssl req -newkey rsa:2048 -nodes -subj "/CN=fjr sweep node" -keyout node.key -out node.csr',
    "printf 'basicConstraints=CA:FALSE\\nextendedKeyUsage=serverAuth,clientAuth\\n' > node.ext",
    "openssl x509 -req -in node.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days 365 "
    "-extfile node.ext -out node.pem",
    "chmod 600 ca.key node.key",
]
TLS = ["--tls-ca-file", "ca.pem", "--tls-cert", "node.pem", "--tls-key", "node.key"]


def test_the_readme_recipe_makes_these_certificates():
    readme = (ROOT / "README.md").read_text()
    for line in CERTIFICATES:
        assert line in readme, line


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_a_sweep_through_a_tls_cluster_on_loopback(tmp_path, short_yaml):
    """A `dask scheduler` and a `dask worker` with the recipe's certificates: the sweep runs
    through them, and a client without the certificates is refused."""
    from distributed import Client
    from distributed.security import Security

    for line in CERTIFICATES:
        subprocess.run(line, shell=True, check=True, cwd=tmp_path, capture_output=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = []

    def start(*args):
        log = open(tmp_path / f"dask{len(procs)}.log", "w")
        proc = subprocess.Popen(
            dask_command(*args), cwd=tmp_path, stdout=log, stderr=log, env=env,
            start_new_session=True,
        )  # fmt: skip
        procs.append((proc, log))

    info = tmp_path / "scheduler.json"
    try:
        start(
            "scheduler", "--protocol", "tls", "--host", "127.0.0.1", "--port", "0",
            "--no-dashboard", "--scheduler-file", str(info), *TLS,
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while not (info.exists() and info.read_text().strip()):
            assert time.monotonic() < deadline, "dask scheduler did not start"
            time.sleep(0.1)
        import json

        address = json.loads(info.read_text())["address"]
        assert address.startswith("tls://127.0.0.1:")
        start("worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard", *TLS)
        own = Security(
            tls_ca_file=str(tmp_path / "ca.pem"),
            tls_client_cert=str(tmp_path / "node.pem"),
            tls_client_key=str(tmp_path / "node.key"),
            require_encryption=True,
        )
        with Client(address, security=own, timeout="30s") as client:
            client.wait_for_workers(1, timeout=90)
            probes = _addresses(client)
        for probe in probes:
            assert _probe(_as(probe, "tcp")) is None, f"{probe} ran a plain client's code"
            assert _probe(probe, Security.temporary()) is None, f"{probe} let a stranger in"
        db = tmp_path / "remote.db"
        args = ["sweep", "--samples", "20", "--db", str(db), "--scenario", str(short_yaml)]
        cwd = os.getcwd()
        os.chdir(tmp_path)  # the recipe's relative file names
        try:
            assert main([*args, "--scheduler", address, "--no-progress", *TLS]) == 0
        finally:
            os.chdir(cwd)
        import sqlite3

        with sqlite3.connect(db) as conn:
            rows = dict(conn.execute("SELECT status, COUNT(*) FROM samples GROUP BY status"))
        assert sum(rows.values()) == 20 and "lost" not in rows
    finally:
        stop_processes(procs)


def test_bad_tls_files_are_one_line_before_any_connection(tmp_path, capsys, monkeypatch):
    def no_connection(scheduler):
        raise AssertionError(f"tried to reach {scheduler}")

    monkeypatch.setattr(driver, "_reachable", no_connection)
    for name in ("ca.pem", "node.pem", "node.key"):
        (tmp_path / name).write_text("not a PEM file\n")
    db = tmp_path / "s.db"
    base = ["sweep", "--samples", "2", "--db", str(db), "--scheduler", "tls://127.0.0.1:8786"]
    files = [str(tmp_path / n) for n in ("ca.pem", "node.pem", "node.key")]
    cases = {
        "cannot use the TLS files": files,
        "TLS file not found": [*files[:2], str(tmp_path / "missing.key")],
        "go together: give all three": files[:2],
    }
    for words, (ca, cert, *key) in cases.items():
        args = [*base, "--tls-ca-file", ca, "--tls-cert", cert]
        assert main([*args, *(["--tls-key", key[0]] if key else [])]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err
    assert not db.exists()
