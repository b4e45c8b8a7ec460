"""Executors: a trial spec goes in, a trial record comes out. The local process pool is the
default; a cluster engine can implement the same two-method interface later."""

from __future__ import annotations

import multiprocessing as mp
from typing import Callable, Iterable, Iterator, Protocol


class Executor(Protocol):
    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator: ...

    def close(self) -> None: ...


class SerialExecutor:
    def map_unordered(self, fn, items):
        for item in items:
            yield fn(item)

    def close(self):
        pass


# a worker process is replaced after this many trials: pydrake never frees a diagram that holds a
# Python LeafSystem (drake#22515; measured with pydrake 1.51.1, a visuomotor trial leaves about
# 12 MB behind: a 1200-trial serial run grew to 16 GB), so a long-lived process grows without
# bound. A fresh worker costs its imports and model loads, a few seconds per TASKS_PER_WORKER trials
TASKS_PER_WORKER = 32


class LocalPoolExecutor:
    """A forkserver process pool: every worker builds its own diagrams (nothing Drake crosses a
    process boundary; specs and records are plain data), and is replaced after `tasks_per_worker`
    trials (the leak above)."""

    def __init__(self, workers: int = 2, initializer=None, tasks_per_worker: int | None = TASKS_PER_WORKER):
        self._pool = mp.get_context("forkserver").Pool(workers, initializer=initializer,
                                                       maxtasksperchild=tasks_per_worker)

    def map_unordered(self, fn, items):
        return self._pool.imap_unordered(fn, list(items), chunksize=1)

    def close(self):
        self._pool.close()
        self._pool.join()

