"""The dataset generators' map: jobs in this process, on a local pool or on Ray, results as they
come, and the files a Ray job sends back written where the driver keeps the dataset."""

from __future__ import annotations

import multiprocessing as mp
import sys

from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.executor import WorkerLost, sigterm_as_interrupt
from drake_grasp.core.store import Interrupted


class JobFailed(DrakeGraspError):
    """A dataset job that raised, or whose worker died on every try (the message says which and how)."""


def map_jobs(fn, jobs, workers: int, init=None, initargs=(), executor: str = "local", address: str | None = None,
             chunksize: int = 1, expected_weights=(), jobs_per_worker: int | None = None):
    """fn(job) for every job, results as they come (unordered): the dataset generators' map.

    local: in this process (workers <= 1) or a forkserver pool of `workers` processes, each first
    running init(*initargs) (a pool that lives for the whole map: a dataset's workers hold their
    renderer and caches, and their Python systems are few). ray: Ray tasks (core.executor_ray, one
    CPU each, no recycling), init run once per worker process; a dead worker's job is tried once
    more. The pool, or the pending Ray tasks, end when the caller stops early. A job that raised (or
    lost its worker twice) on Ray raises JobFailed naming the job. jobs_per_worker: a worker process is
    replaced after that many jobs (jobs that run physics trials: pydrake's leak, see
    core.executor.TASKS_PER_WORKER); None: never."""
    jobs = list(jobs)
    if not jobs:
        return
    if executor == "ray":
        from functools import partial

        from drake_grasp.core.executor_ray import RayExecutor

        ex = RayExecutor(workers, address, initializer=partial(init, *initargs) if init is not None else None,
                         tasks_per_worker=jobs_per_worker, expected_weights=expected_weights)
        try:
            with sigterm_as_interrupt():
                for result in ex.map_unordered(fn, jobs):
                    yield result
        except WorkerLost as e:
            raise JobFailed(f"job {e.item!r}: {e.reason}") from None
        finally:
            ex.close()
        return
    if executor != "local":
        raise ValueError(f"executor must be 'local' or 'ray', not {executor!r}")
    if workers <= 1:
        if init is not None:
            init(*initargs)
        yield from map(fn, jobs)
        return
    pool = mp.get_context("forkserver").Pool(workers, initializer=init, initargs=initargs,
                                             maxtasksperchild=jobs_per_worker)
    finished = False
    try:
        with sigterm_as_interrupt():  # SIGTERM stops a dataset as Ctrl-C does
            yield from pool.imap_unordered(fn, jobs, chunksize=chunksize)
        finished = True
    finally:
        if finished:
            pool.close()
        else:  # Ctrl-C, SIGTERM, an error or the caller stopping: the queued jobs must not run on
            pool.terminate()
        pool.join()


def write_files(folder, files: dict) -> None:
    """Writes {relative path: bytes} under `folder` in their order, each through a temporary file and
    a rename (a file exists only when whole): a job's outputs sent back to the driver (Ray), written
    as a local worker writes them."""
    from pathlib import Path

    folder = Path(folder)
    for rel, data in files.items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(data)
        tmp.replace(path)


def interruptible(results, kept):
    """`results` (a map_jobs generator) passed through. Ctrl-C or SIGTERM (the map stops its workers)
    becomes an Interrupted whose message is kept(), said after the progress line: what the folder
    keeps and how to finish it."""
    try:
        yield from results
    except KeyboardInterrupt:
        results.close()
        sys.stderr.write("\n")
        raise Interrupted(kept()) from None
