"""The on-disk cache (compiled libraries, arm designs): private to its user, and self-healing.

Everything the package caches lives under `cache_dir()` (`FJR_CACHE_DIR`, else
`$XDG_CACHE_HOME/fjr_drake`, else `~/.cache/fjr_drake`). Two rules hold before
anything is read from it:

- **It is the user's alone** (`check_private`): the cache directory is created
  with mode 0700; the directory, its subdirectories and every file read from it
  must be owned by the user running the command and be writable by nobody else
  (no group or world write bit). A compiled library is `dlopen`ed and runs as the
  user: whoever could replace it would choose that code. Each directory above the
  cache must be owned by the user or by root, and one that others can write
  (`/tmp`) must carry the sticky bit, so that no other user can rename the cache
  away. A violation is refused with one line (`CacheError`) naming the path and
  the `chmod` that fixes it, before anything is loaded.
- **Each artefact is checked before use** (`verified`): beside each cached file
  `F` a manifest `F.manifest` (JSON) records the digest of the artefact's inputs (the C
  source and flags, or a design's specification) and the SHA-256 and size of its
  content. A file that is empty, truncated, changed after it was written, built
  from other inputs (a foreign file under the right name) or without a manifest
  is detected before it is opened or `dlopen`ed, removed with one line on stderr
  saying so, and rebuilt by the caller.

Writes are atomic and safe for concurrent processes (`publish`): the content and
the manifest are written to temporary files in the same directory and renamed
into place, the manifest first, so that a reader that sees the file also sees its
manifest. Two processes that build the same artefact write the same bytes (the
compiler is run on a relative file name, so the build is reproducible), and the
last rename wins.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import sys
import uuid
from pathlib import Path

from fjr_drake.errors import CacheError

__all__ = [
    "MANIFEST_FORMAT",
    "cache_dir",
    "cache_subdir",
    "check_private",
    "content_digest",
    "manifest_path",
    "publish",
    "remove",
    "verified",
]

#: The manifest's format tag: a manifest of another format is not trusted (rebuilt).
MANIFEST_FORMAT = "fjr_drake.cache/1"
#: The mode of the cache directory and its subdirectories (rwx for the user only).
PRIVATE_DIR_MODE = 0o700
#: Where the cache is named, for messages.
_WHERE = "FJR_CACHE_DIR"


def _root() -> Path:
    root = os.environ.get("FJR_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "fjr_drake"
    )
    return Path(root)


def _unusable(path: Path, reason: str) -> CacheError:
    return CacheError(
        f"the cache directory {path} cannot be used ({reason}); set {_WHERE} to a "
        "directory of your own that can be written, e.g. FJR_CACHE_DIR=$HOME/.cache/fjr_drake"
    )


def _mkdir_private(path: Path) -> None:
    try:
        path.mkdir(mode=PRIVATE_DIR_MODE, parents=True, exist_ok=True)
    except OSError as exc:
        raise _unusable(path, exc.strerror or type(exc).__name__) from None
    if not path.is_dir():
        raise _unusable(path, "it is a file, not a directory")


def cache_dir() -> Path:
    """The cache directory, created (mode 0700) if absent and checked (`check_private`)."""
    path = _root()
    _mkdir_private(path)
    if not os.access(path, os.W_OK | os.X_OK):
        raise _unusable(path, "it is not writable")
    check_private(path, ancestors=True)
    return path


def cache_subdir(name: str) -> Path:
    """`cache_dir()/name`, created with mode 0700 and checked."""
    path = cache_dir() / name
    _mkdir_private(path)
    check_private(path)
    return path


def check_private(path: Path, ancestors: bool = False) -> None:
    """Raise CacheError (one line) unless `path` is owned by this user and writable by no
    one else; with `ancestors`, also each directory above it (module docstring)."""
    me = os.geteuid()
    try:
        # the cache's own root may be a link the user made; nothing below it may be one
        st = path.stat() if ancestors else path.lstat()
    except FileNotFoundError:
        return  # nothing to trust yet
    except OSError as exc:
        raise _unusable(path, exc.strerror or type(exc).__name__) from None
    what = "directory" if stat.S_ISDIR(st.st_mode) else "file"
    if stat.S_ISLNK(st.st_mode):
        raise CacheError(
            f"refusing the cache {what} {path}: it is a symbolic link (another user could "
            "point it elsewhere); remove it and run again"
        )
    if st.st_uid != me:
        raise CacheError(
            f"refusing the cache {what} {path}: it is owned by uid {st.st_uid}, not by you "
            f"(uid {me}), so its contents could be anyone's; remove it, or set {_WHERE} to "
            "a directory of your own"
        )
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        who = {stat.S_IWGRP: "group-", stat.S_IWOTH: "world-"}.get(
            st.st_mode & (stat.S_IWGRP | stat.S_IWOTH), "group- and world-"
        )
        raise CacheError(
            f"refusing the cache {what} {path}: it is {who}writable (mode "
            f"{stat.S_IMODE(st.st_mode):04o}), so another user could replace what it holds; "
            f"run `chmod go-w {path}` (and remove anything you did not put there)"
        )
    if not ancestors:
        return
    for parent in path.resolve().parents:
        try:
            pst = parent.stat()
        except OSError:
            continue
        if pst.st_uid not in (me, 0):
            raise CacheError(
                f"refusing the cache {path}: the directory above it, {parent}, is owned by "
                f"uid {pst.st_uid}, who could replace the cache; set {_WHERE} to a directory "
                "of your own"
            )
        if pst.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and not pst.st_mode & stat.S_ISVTX:
            raise CacheError(
                f"refusing the cache {path}: the directory above it, {parent}, can be written "
                f"by others (mode {stat.S_IMODE(pst.st_mode):04o}, no sticky bit), who could "
                f"replace the cache; set {_WHERE} to a directory of your own"
            )


def manifest_path(path: Path) -> Path:
    """The manifest of the cached file `path`: `path` + ".manifest" (JSON)."""
    return path.with_name(path.name + ".manifest")


def content_digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _say(message: str) -> None:
    print(f"fjr_drake: cache: {message}", file=sys.stderr, flush=True)


def remove(path: Path, why: str) -> None:
    """Remove the cached file `path` and its manifest, saying so in one line."""
    for p in (path, manifest_path(path)):
        try:
            p.unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise CacheError(
                f"cannot remove the bad cache file {p} ({why}): {exc.strerror}; remove it by hand"
            ) from None
    _say(f"{path} {why}: removed, making it again")


def _problem(path: Path, inputs: str) -> tuple[str | None, bytes | None]:
    """(what is wrong with the cached file `path`, or None; its content when it is good)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        return f"cannot be read ({exc.strerror})", None
    if not data:
        return "is empty", None
    man = manifest_path(path)
    check_private(man)
    try:
        manifest = json.loads(man.read_text())
    except FileNotFoundError:
        return "has no manifest (not written by this package, or cut short)", None
    except (OSError, ValueError) as exc:
        return f"has an unreadable manifest ({type(exc).__name__})", None
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        return "has a manifest of another format", None
    if manifest.get("inputs") != inputs:
        return "was made from other inputs than its name says (a foreign file)", None
    written = manifest.get("bytes")
    if written != len(data):
        how = (
            "cut short or changed"
            if isinstance(written, int) and len(data) < written
            else "changed"
        )
        return f"is {len(data)} bytes, but {written} were written ({how})", None
    if manifest.get("sha256") != content_digest(data):
        return "was changed after it was written (its SHA-256 differs)", None
    return None, data


def verified(path: Path, inputs: str) -> bytes | None:
    """The content of the cached file `path` if it is present and good (private, with a
    manifest whose inputs digest is `inputs` and whose content digest matches); None if it
    is absent, or was bad (then it is removed, with one line saying why)."""
    if not path.exists() and not path.is_symlink():
        return None
    check_private(path)
    problem, data = _problem(path, inputs)
    if problem is None:
        return data
    remove(path, problem)
    return None


def publish(path: Path, data: bytes, inputs: str, extra: dict | None = None) -> None:
    """Write `data` to the cached file `path` with its manifest, atomically (module docstring)."""
    manifest = {
        "format": MANIFEST_FORMAT,
        "inputs": inputs,
        "bytes": len(data),
        "sha256": content_digest(data),
        **(extra or {}),
    }
    tag = f".{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    man = manifest_path(path)
    tmp_data, tmp_man = path.with_name(path.name + tag), man.with_name(man.name + tag)
    try:
        _write_private(tmp_man, json.dumps(manifest, sort_keys=True).encode())
        _write_private(tmp_data, data)
        os.replace(tmp_man, man)
        os.replace(tmp_data, path)
    except BaseException as exc:  # a full disk, or Ctrl-C: leave no temporary file
        for p in (tmp_man, tmp_data):
            p.unlink(missing_ok=True)
        if not isinstance(exc, OSError):
            raise
        raise CacheError(
            f"cannot write the cache file {path}: {exc.strerror or exc}; free space or set "
            f"{_WHERE} to another directory"
        ) from None


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
