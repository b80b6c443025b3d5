"""The cache: a bad artefact is detected before use, removed and rebuilt; a cache that another
user could write is refused before anything is loaded from it; concurrent builds are safe."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fjr_drake import cache
from fjr_drake.codegen.tape import Tape, compile_tape
from fjr_drake.errors import CacheError
from fjr_drake.scenario import designs as scenario_designs

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def own_cache(tmp_path, monkeypatch) -> Path:
    """A fresh cache directory of this test (pytest's tmp_path is private: mode 0700)."""
    root = tmp_path / "cache"
    monkeypatch.setenv("FJR_CACHE_DIR", str(root))
    return root


def _square_plus(tag: float):
    """A compiled f(a) = a * a + tag (a distinct library for each tag)."""
    tape = Tape()
    (a,) = tape.inputs(1)
    return compile_tape(tape, [a * a + tag], "t_cache")


def _library(root: Path) -> Path:
    (lib,) = root.glob("t_cache_*.so")
    return lib


def test_the_cache_is_created_private(own_cache):
    f = _square_plus(1.0)
    assert f(np.array([3.0]))[0] == 10.0
    assert own_cache.stat().st_mode & 0o777 == 0o700
    lib = _library(own_cache)
    assert lib.stat().st_mode & 0o077 == 0
    manifest = json.loads(cache.manifest_path(lib).read_text())
    assert manifest["sha256"] == cache.content_digest(lib.read_bytes())
    assert manifest["bytes"] == lib.stat().st_size


def _replace(path: Path, data: bytes) -> None:
    """Give `path` new content as a new file: this process has the old one mapped (it loaded
    it), and cutting a mapped file in place would crash it (SIGBUS) when it touches it."""
    tmp = path.with_name(path.name + ".new")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _corrupt(kind: str, lib: Path) -> str:
    """Damage the cached library `lib` one way; the words the one-line notice must hold."""
    data = lib.read_bytes()
    if kind == "truncated":
        _replace(lib, data[: len(data) // 2])
        return "cut short"
    if kind == "empty":
        _replace(lib, b"")
        return "is empty"
    if kind == "tampered":  # same size, one byte changed
        _replace(lib, data[:100] + bytes([data[100] ^ 0xFF]) + data[101:])
        return "was changed after it was written"
    if kind == "foreign":  # another library under this name, with a manifest that fits it
        other = json.loads(cache.manifest_path(lib).read_text())
        other.update(inputs="0" * 64, sha256=cache.content_digest(data))
        cache.manifest_path(lib).write_text(json.dumps(other))
        return "a foreign file"
    if kind == "no_manifest":
        cache.manifest_path(lib).unlink()
        return "has no manifest"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["truncated", "empty", "tampered", "foreign", "no_manifest"])
def test_a_bad_library_is_removed_and_rebuilt_before_it_is_loaded(own_cache, capfd, kind):
    """In a new process (the library is not loaded yet), as a user's next command would:
    a damaged library must not be dlopened (a truncated one crashed with SIGBUS)."""
    _square_plus(2.0)
    lib = _library(own_cache)
    good = lib.read_bytes()
    words = _corrupt(kind, lib)
    code = (
        "import numpy as np\n"
        "from fjr_drake.codegen.tape import Tape, compile_tape\n"
        "t = Tape(); (a,) = t.inputs(1)\n"
        "print(compile_tape(t, [a * a + 2.0], 't_cache')(np.array([3.0]))[0])\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "11.0"
    notice = [line for line in done.stderr.splitlines() if "fjr_drake: cache:" in line]
    assert len(notice) == 1 and words in notice[0] and "removed, making it again" in notice[0]
    assert lib.read_bytes() == good  # rebuilt: the same bytes (a reproducible build)


def test_a_group_writable_cache_is_refused_before_loading(own_cache):
    _square_plus(3.0)
    lib = _library(own_cache)
    os.chmod(own_cache, 0o770)
    with pytest.raises(CacheError, match=r"cache directory .* is group-writable .*chmod go-w"):
        _square_plus(3.0)
    os.chmod(own_cache, 0o700)
    os.chmod(lib, 0o602)
    with pytest.raises(CacheError, match=r"cache file .* is world-writable"):
        _square_plus(3.0)
    os.chmod(lib, 0o600)
    os.chmod(cache.manifest_path(lib), 0o660)
    with pytest.raises(CacheError, match=r"\.so\.manifest: it is group-writable"):
        _square_plus(3.0)


def test_a_cache_of_another_user_is_refused(own_cache):
    if os.geteuid() != 0:
        pytest.skip("needs root to give a file to another user")
    _square_plus(4.0)
    lib = _library(own_cache)
    os.chown(lib, 65534, 65534)
    with pytest.raises(CacheError, match=r"owned by uid 65534, not by you"):
        _square_plus(4.0)
    os.chown(lib, 0, 0)
    os.chown(own_cache, 65534, 65534)
    with pytest.raises(CacheError, match=r"cache directory .* owned by uid 65534"):
        _square_plus(4.0)


def test_a_directory_above_the_cache_that_others_can_write_is_refused(tmp_path, monkeypatch):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)  # no sticky bit: anyone could rename the cache away
    monkeypatch.setenv("FJR_CACHE_DIR", str(shared / "cache"))
    with pytest.raises(CacheError, match=r"the directory above it, .*shared, can be written"):
        cache.cache_dir()
    os.chmod(shared, 0o1777)  # like /tmp: allowed
    assert cache.cache_dir() == shared / "cache"


def test_an_unusable_cache_directory_names_fjr_cache_dir(tmp_path, monkeypatch):
    afile = tmp_path / "afile"
    afile.write_text("x")
    monkeypatch.setenv("FJR_CACHE_DIR", str(afile / "cache"))
    with pytest.raises(CacheError, match=r"cannot be used .*set FJR_CACHE_DIR to"):
        cache.cache_dir()


def test_a_changed_cached_design_is_not_used(own_cache, tmp_path):
    """A design in the cache is read only through its manifest: a copy with P x 10 (still
    valid JSON) is refused and removed, not used."""
    designs = cache.cache_subdir("designs")
    text = (ROOT / "fjr_drake" / "data" / "default_design.json").read_text()
    key = "ab" * 10
    path = designs / f"arm_{key}.json"
    cache.publish(path, text.encode(), key)
    assert scenario_designs._design_file(str(path)).gamma > 0
    scenario_designs._design_file.cache_clear()
    data = json.loads(text)
    data["P"] = (np.array(data["P"]) * 10).tolist()
    path.write_text(json.dumps(data))
    with pytest.raises(Exception, match=r"the cached design .* is gone or was bad"):
        scenario_designs._design_file(str(path))
    assert not path.exists()
    scenario_designs._design_file.cache_clear()


def test_concurrent_builds_of_one_library_are_safe(own_cache):
    """Four processes build the same new library at once: each loads a good one, and the
    cache ends with one library whose manifest matches it."""
    code = (
        "import numpy as np\n"
        "from fjr_drake.codegen.tape import Tape, compile_tape\n"
        "t = Tape(); (a,) = t.inputs(1)\n"
        "print(compile_tape(t, [a * a + 5.0], 't_cache')(np.array([2.0]))[0])\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [
        subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=env)
        for _ in range(4)
    ]
    outs = [p.communicate(timeout=180)[0].decode().strip() for p in procs]
    assert outs == ["9.0"] * 4
    lib = _library(own_cache)
    assert cache.verified(lib, json.loads(cache.manifest_path(lib).read_text())["inputs"])
    assert not list(own_cache.glob("*.tmp")) and not list(own_cache.glob("tmp*"))


def test_a_full_disk_is_one_line_and_leaves_no_temporary_file(own_cache, monkeypatch):
    import errno

    def full(path, data):
        Path(path).write_bytes(data[:10])  # a partial temporary file, as a full disk leaves
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(cache, "_write_private", full)
    with pytest.raises(
        CacheError, match=r"cannot write the cache file .*No space left.*free space"
    ):
        _square_plus(7.0)
    assert [p.name for p in own_cache.iterdir()] == []  # nothing half-written stays
