"""A pool of worker processes for the studies: one task per item, results in order.

Workers are fresh interpreters (the "spawn" start method), not forks: forking a
process that holds Drake's and numpy's threads is unsafe (a forked child can
inherit a lock another thread held). So a script that calls a study with
workers > 1 must guard its entry point with `if __name__ == "__main__":`, as
Python's multiprocessing asks of every spawned pool.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

from tqdm import tqdm

__all__ = ["map_in_pool", "worker_pool"]


@contextlib.contextmanager
def worker_pool(workers: int = 2):
    """A pool of `workers` spawned processes for several `map_in_pool` calls (None for
    1: those run in this process); shut down on exit."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        yield None
        return
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        yield pool
    finally:
        pool.shutdown()


def map_in_pool(
    fn: Callable,
    *iterables: Iterable,
    workers: int = 2,
    progress: bool = True,
    desc: str = "running",
    unit: str = "run",
    pool=None,
) -> list:
    """`[fn(*args) for args in zip(*iterables)]`, on `workers` processes (1: in this
    one) or on an open `worker_pool`, with a progress bar; `fn` must be a module-level
    function of picklable arguments."""
    items = list(zip(*iterables, strict=True))
    if pool is None:
        with worker_pool(workers) as own:
            if own is None:
                return _collect((fn(*args) for args in items), len(items), progress, desc, unit)
            return map_in_pool(fn, *iterables, progress=progress, desc=desc, unit=unit, pool=own)
    stream = pool.map(fn, *zip(*items, strict=True)) if items else iter(())
    return _collect(stream, len(items), progress, desc, unit)


def _collect(stream, total: int, progress: bool, desc: str, unit: str) -> list:
    bar = tqdm(total=total, desc=desc, unit=unit, disable=not progress)
    results = []
    try:
        for result in stream:
            results.append(result)
            bar.update()
    finally:
        bar.close()
    return results
