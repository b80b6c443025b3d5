"""Every exception the package raises on purpose, each with a builtin base.

A caller can catch them by the builtin kind (`ValueError` for input that
cannot be used, `RuntimeError` for a computation or a resource that failed),
or by the precise class, or all of the package's own by the mixin `FjrError`.
The command line (`fjr_drake.cli`) turns each into a one-line message
(`one_line`) and exit status 2.
"""

from __future__ import annotations

__all__ = [
    "CacheError",
    "CompilerNotFound",
    "DesignError",
    "EnvironmentFault",
    "FjrError",
    "InfeasibleDesign",
    "InputFileError",
    "ModelFileError",
    "SolverStatusError",
    "SweepClusterError",
    "SweepDBError",
    "SweepStoreError",
    "VerificationError",
    "one_line",
]


def one_line(text: object) -> str:
    """`text` (e.g. an exception) on one line: its lines joined with spaces, runs of
    whitespace collapsed."""
    return " ".join(str(text).split())


class FjrError(Exception):
    """Mixin of every exception of the package (each also has a builtin base)."""


class DesignError(FjrError, RuntimeError):
    """Base of the errors by which the H-infinity design refuses to return a result."""


class InfeasibleDesign(DesignError):  # noqa: N818 (a name users already catch)
    """The design's specification has no solution; says which condition failed and what
    to relax."""

    def __init__(self, condition: str, reason: str, relax: str):
        self.condition = condition
        self.reason = reason
        self.relax = relax
        super().__init__(f"infeasible design [{condition}]: {reason}. To relax: {relax}.")


class SolverStatusError(DesignError):
    """The SDP solver returned a status other than solved (and no proof of infeasibility)."""


class VerificationError(DesignError):
    """A design does not pass the independent checks of `design.certificate.verify`."""


class EnvironmentFault(FjrError, RuntimeError):  # noqa: N818
    """The machine, not the input, keeps a computation from running: no C compiler, an
    unusable or untrusted cache, a library that does not load, memory, a wall-clock budget
    spent by a whole batch. A sweep stops on it and stores nothing for the samples it
    concerns (they are no results); the message says what to fix."""


class CompilerNotFound(EnvironmentFault):
    """The compiled engines need a C compiler and none was found."""

    def __init__(
        self,
        what: str = "the compiled paths",
        instead: str = "use engine: python for the pure-Python evaluation",
    ):
        self.what, self.instead = what, instead
        super().__init__(
            f"no C compiler found (set CC, or install gcc), needed by {what}; {instead}"
        )

    def __reduce__(self):  # rebuilt from its parts (a Dask task's error travels pickled)
        return (type(self), (self.what, self.instead))


class CacheError(EnvironmentFault):
    """The cache directory (`FJR_CACHE_DIR`) cannot be used or trusted: not writable,
    owned by another user, writable by others, or a file in it that cannot be written or
    removed. The message names the path and the fix."""


class SweepClusterError(FjrError, RuntimeError):
    """The Dask cluster could not run a sweep's tasks (not a failing sample); the rows
    committed so far are kept."""


class SweepDBError(FjrError, ValueError):
    """A file that cannot serve as this sweep's DB: not a sweep DB, another format, another
    configuration, or a path where it cannot be read or written. Nothing was written."""


class SweepStoreError(FjrError, RuntimeError):
    """Reading or writing a sweep DB failed (disk full, I/O error, lock held too long); the
    rows committed before are kept."""


class InputFileError(FjrError, ValueError):
    """An input file (scenario, uncertainty model) that cannot be loaded: missing, a directory,
    not YAML, or a value its schema rejects. The message names the file (and the line when
    the YAML parser knows it)."""


class ModelFileError(FjrError, ValueError):
    """A URDF or SDFormat model file that cannot be read as the package's arm (a serial
    chain of two parallel revolute joints, fixed base, centres of mass on the links'
    lines, gravity in the arm's plane), or a value it lacks and no argument gives. The
    message says what was found and what is needed."""
