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


class LocalPoolExecutor:
    """A forkserver process pool: every worker builds its own diagrams (nothing Drake crosses a
    process boundary; specs and records are plain data)."""

    def __init__(self, workers: int = 2, initializer=None):
        self._pool = mp.get_context("forkserver").Pool(workers, initializer=initializer)

    def map_unordered(self, fn, items):
        return self._pool.imap_unordered(fn, list(items), chunksize=1)

    def close(self):
        self._pool.close()
        self._pool.join()

