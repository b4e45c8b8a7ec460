"""Executors: a trial spec goes in, a trial record comes out, in any order.

`LocalPoolExecutor` runs each item in a worker process of its own making (forkserver): every worker
builds its own diagrams (nothing Drake crosses a process boundary; specs and records are plain
data), is replaced after `tasks_per_worker` items (pydrake's leak, below), and when it dies (killed,
out of memory) its item is run once more on a fresh worker and then given up with the reason: the
map always ends. `SerialExecutor` runs the items in this process (tests, debugging). A cluster engine
implements the same two methods.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import traceback
from collections import deque
from multiprocessing.connection import wait
from typing import Callable, Iterable, Iterator, Protocol

# a worker process is replaced after this many trials: pydrake never frees a diagram that holds a
# Python LeafSystem (drake#22515; measured with pydrake 1.51.1, a visuomotor trial leaves about
# 12 MB behind: a 1200-trial serial run grew to 16 GB), so a long-lived process grows without
# bound. A fresh worker costs its imports and model loads, a few seconds per TASKS_PER_WORKER trials
TASKS_PER_WORKER = 32
# the memory a busy worker holds (measured: ~700 MB for a Niryo or visuomotor trial), for the
# check of --workers against the machine
WORKER_MEMORY_MB = 800


class Executor(Protocol):
    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator: ...

    def close(self) -> None: ...


class WorkerLost(Exception):
    """An item whose worker died (or raised) on every try; `reason` says how."""

    def __init__(self, item, reason: str):
        super().__init__(reason)
        self.item, self.reason = item, reason


class SerialExecutor:
    def map_unordered(self, fn, items):
        for item in items:
            yield fn(item)

    def close(self):
        pass


def _worker_main(conn, initializer):
    # Ctrl-C reaches the whole process group: the leader stops the workers itself, so a worker
    # ignores it rather than printing a traceback mid-trial
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the leader is gone
            return
        if msg is None:
            return
        fn, item = msg
        try:
            result = ("ok", fn(item))
        except Exception as e:  # the item's own error, not a dead worker: reported, not retried
            result = ("raised", f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=5)}")
        try:
            conn.send(result)
        except (BrokenPipeError, OSError):  # the leader died while this item ran: nothing to report to
            return


def exit_reason(exitcode: int | None) -> str:
    """A worker's end in words: 'killed by signal 9 (SIGKILL)' or 'exit code 3'."""
    if exitcode is None:
        return "still running"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "?"
        return f"killed by signal {-exitcode} ({name})"
    return f"exit code {exitcode}"


class _Worker:
    def __init__(self, ctx, initializer):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, initializer), daemon=True)
        self.process.start()
        child.close()
        self.item, self.tries, self.done = None, 0, 0

    def stop(self, timeout: float = 5.0):
        try:
            self.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(2)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class LocalPoolExecutor:
    """`workers` processes, each replaced after `tasks_per_worker` items (None: never) and when it
    dies. An item whose worker dies is run again once (`retries`) on a fresh worker; after that, or
    if `fn` raised, `on_lost(item, reason)` gives its result (default: a WorkerLost is raised)."""

    def __init__(self, workers: int = 2, initializer=None, tasks_per_worker: int | None = TASKS_PER_WORKER,
                 retries: int = 1, on_lost: Callable | None = None):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, not {workers}")
        self._ctx = mp.get_context("forkserver")
        self._n, self._init, self._per = int(workers), initializer, tasks_per_worker
        self._retries, self._on_lost = int(retries), on_lost
        self._workers: list[_Worker] = []

    def _lost(self, item, reason: str):
        if self._on_lost is None:
            raise WorkerLost(item, reason)
        return self._on_lost(item, reason)

    def map_unordered(self, fn, items):
        queue = deque((item, 0) for item in items)
        try:
            while queue or any(w.item is not None for w in self._workers):
                # keep every worker busy: start or reuse one per queued item
                while queue and (len(self._workers) < self._n or any(w.item is None for w in self._workers)):
                    idle = next((w for w in self._workers if w.item is None), None)
                    if idle is None:
                        idle = _Worker(self._ctx, self._init)
                        self._workers.append(idle)
                    idle.item, idle.tries = queue.popleft()
                    try:
                        idle.conn.send((fn, idle.item))
                    except (OSError, BrokenPipeError):
                        pass  # found dead below
                busy = [w for w in self._workers if w.item is not None]
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
                for w in busy:
                    if w.conn in ready or w.process.sentinel in ready:
                        result = self._collect(w, queue)
                        if result is not _NOTHING:
                            yield result
        finally:
            self.close()

    def _collect(self, w: _Worker, queue):
        item, tries = w.item, w.tries
        msg = None
        if w.conn.poll():
            try:
                msg = w.conn.recv()
            except (EOFError, OSError):
                msg = None
        if msg is not None:
            w.item, w.done = None, w.done + 1
            if self._per is not None and w.done >= self._per:
                self._replace(w)
            kind, value = msg
            return value if kind == "ok" else self._lost(item, f"raised {value}")
        # no answer and the process ended: the worker died with the item
        w.process.join(1)
        reason = exit_reason(w.process.exitcode)
        self._replace(w, stop=False)
        if tries < self._retries:
            queue.appendleft((item, tries + 1))
            return _NOTHING
        return self._lost(item, f"worker {reason} (tried {tries + 1} times)")

    def _replace(self, w: _Worker, stop: bool = True):
        if stop:
            w.stop()
        else:
            w.conn.close()
        self._workers.remove(w)

    def close(self):
        for w in list(self._workers):
            if w.item is not None:  # interrupted mid-item: stop it now, nothing of it is kept
                w.process.terminate()
            w.stop(timeout=2.0 if w.item is None else 0.5)
        self._workers.clear()


_NOTHING = object()


def check_workers(workers: int, trials: int | None = None, flag: str = "--workers") -> tuple[int, str | None]:
    """`workers` checked against this machine before any work: (workers to start, a warning or
    None). Raises ValueError naming the flag and the numbers when they cannot run here."""
    if workers < 1:
        raise ValueError(f"{flag} must be >= 1, not {workers}")
    cores = os.cpu_count() or 1
    available = _available_memory_mb()
    if available is not None and workers * WORKER_MEMORY_MB > available:
        raise ValueError(f"{flag} {workers}: each worker holds about {WORKER_MEMORY_MB} MB and "
                         f"{available:.0f} MB are available; use at most {max(1, int(available // WORKER_MEMORY_MB))}")
    warning = None
    if workers > cores:
        warning = f"{flag} {workers} on {cores} cores: the workers will share them (no faster than {cores})"
    if trials is not None and 0 < trials < workers:
        workers = trials
    return workers, warning


def _available_memory_mb() -> float | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM stops a campaign as Ctrl-C does (workers stopped, finished trials kept)."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave it
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
