"""A pool of worker processes for the studies: one task per item, results in order.

Workers are fresh interpreters (the "spawn" start method), not forks: forking a
process that holds Drake's and numpy's threads is unsafe (a forked child can
inherit a lock another thread held). So a script that calls a study with
workers > 1 must guard its entry point with `if __name__ == "__main__":`, as
Python's multiprocessing asks of every spawned pool.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

from tqdm import tqdm

__all__ = ["map_in_pool"]


def map_in_pool(
    fn: Callable,
    *iterables: Iterable,
    workers: int = 2,
    progress: bool = True,
    desc: str = "running",
    unit: str = "run",
) -> list:
    """`[fn(*args) for args in zip(*iterables)]`, on `workers` processes (1: in this
    one), with a progress bar; `fn` must be a module-level function of picklable
    arguments."""
    items = list(zip(*iterables, strict=True))
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    bar = tqdm(total=len(items), desc=desc, unit=unit, disable=not progress)
    results = []
    pool = None
    try:
        if workers == 1:
            stream = (fn(*args) for args in items)
        else:
            context = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
            stream = pool.map(fn, *zip(*items, strict=True)) if items else iter(())
        for result in stream:
            results.append(result)
            bar.update()
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    return results
