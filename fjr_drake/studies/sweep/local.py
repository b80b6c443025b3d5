"""How `fjr sweep` starts the workers of its local Dask cluster: forked, where it can.

Dask's default start method ("spawn") makes each worker a new interpreter, which
imports distributed, fjr_drake and pydrake again before its first task. Forked
from the command's process, which has imported them already, a worker starts at
once. Measured on the project's machine (2 cores, load 6.3 to 6.6), a local
cluster of 2 workers and one task each: spawn 2.7 to 4.0 s to start, 1.8 s for
the first tasks, 1.0 s to close; fork 0.9 s, 0.2 to 0.3 s and 0.05 s.

`forked_local_workers()` sets Dask's `distributed.worker.multiprocessing-method`
for the duration of a command; the driver reads it when it makes the cluster
(an existing `--scheduler` is not concerned). Where the platform has no fork
(Windows; macOS, where fork is unsafe with system frameworks), Dask's default stays.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import sys

__all__ = ["forked_local_workers"]


@contextlib.contextmanager
def forked_local_workers():
    """Within: new local Dask workers are forked from this process (Linux)."""
    if sys.platform != "linux" or "fork" not in multiprocessing.get_all_start_methods():
        yield
        return
    import dask
    import distributed  # noqa: F401 (its defaults first: leaving the `set` restores them)

    with dask.config.set({"distributed.worker.multiprocessing-method": "fork"}):
        yield
