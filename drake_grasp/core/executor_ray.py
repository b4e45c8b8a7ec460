"""`RayExecutor`: the executor interface (`map_unordered`, `close`) on a Ray cluster.

The only module that imports ray (an optional extra: pip install -e '.[ray]'). Same semantics as
`LocalPoolExecutor`: each item runs as one Ray task (one CPU) in a worker process that builds its
own diagrams (specs and records are plain data); a worker process is replaced after
`tasks_per_worker` tasks (Ray's `max_calls`, against pydrake's leak); a task whose worker dies
(killed, out of memory, its node lost) is submitted once more and then given up through
`on_lost(item, reason)`; an exception raised by `fn` itself is given up at once (it would raise
again). The driver gets each result as it finishes (run_stored_campaign commits it). close()
cancels what is still pending; a local Ray instance this process started stops when it exits.

`expected_weights` [(path, sha256)]: checked on each worker process before its first task; a file
with another SHA-256 (a node installed with other weights) raises `NodeWeightsError` naming the
node, and the campaign stops there rather than storing wrong trials.
"""

from __future__ import annotations

import atexit
import os
import socket
import uuid
from typing import Callable

from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.executor import TASKS_PER_WORKER, WorkerLost

try:
    import ray
    from ray.exceptions import RayTaskError
except ImportError:  # ray is optional: RayExecutor() says how to get it
    ray = None


class NodeWeightsError(DrakeGraspError):
    """A node whose weights files differ from the ones the campaign config records."""


def require_ray():
    if ray is None:
        raise DrakeGraspError("Ray is not installed: pip install -e '.[ray]'")
    return ray


# the niceness of the workers of a local Ray instance this process starts (Ray's default is 15)
WORKER_NICENESS = 0

# per worker process: the maps (one token each) whose initializer and weights check it has run. A
# Ray worker process may serve several campaigns of one driver (visuomotor.protocol runs many), so
# each map checks its own weights once per process; a recycled worker is a fresh process.
_READY: set = set()


def _node_name() -> str:
    try:
        ip = ray.util.get_node_ip_address()
    except Exception:
        ip = "?"
    return f"{socket.gethostname()} ({ip})"


def check_weights_here(expected) -> None:
    """Raises NodeWeightsError naming this node when a file of `expected` [(path, sha256)] is missing
    or has another SHA-256."""
    from drake_grasp.core.weights import weights_sha256

    for path, sha in expected:
        if not os.path.isfile(path):
            raise NodeWeightsError(f"node {_node_name()}: weights file {path} is missing; "
                                   "install the project and its models on every node")
        got = weights_sha256(path)
        if got != sha:
            raise NodeWeightsError(f"node {_node_name()}: {path} has SHA-256 {got}, the campaign config records {sha}; "
                                   "install the same models on every node")


def _task(fn, item, initializer, expected, token):
    if token not in _READY:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        try:  # one thread per trial: the cluster's CPUs are the parallelism
            import torch

            torch.set_num_threads(1)
        except ImportError:
            pass
        if expected:
            check_weights_here(expected)
        if initializer is not None:
            initializer()
        _READY.add(token)
    return fn(item)


def connect(workers: int = 2, address: str | None = None) -> None:
    """Connects this process to Ray once: to the cluster at `address` (or RAY_ADDRESS), or else a
    local instance with `workers` CPUs started now (its start-up is the expensive part: later
    campaigns of this process, e.g. visuomotor.protocol's many, reuse it; it stops at exit)."""
    require_ray()
    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    # the workers import this project as the driver does (a node started by `ray start` has the
    # environment of that command; this passes the driver's PYTHONPATH along)
    env_vars = {"PYTHONPATH": os.environ.get("PYTHONPATH", ""), "OMP_NUM_THREADS": "1"}
    if os.environ.get("DRAKE_GRASP_OBJECTS"):  # the object library (each node needs its own copy)
        env_vars["DRAKE_GRASP_OBJECTS"] = os.environ["DRAKE_GRASP_OBJECTS"]
    env = {"env_vars": env_vars}
    if address:
        ray.init(address=address, runtime_env=env, log_to_driver=False)
    else:
        # Ray runs its workers at niceness 15, below every other process, so that they never starve
        # its own daemons. On a machine whose CPUs all run trials, every driver, daemon or system
        # wake-up then preempts a trial: measured on 2 cores, 0.88-0.90x the local pool's trials per
        # minute at 15 against WORKER_NICENESS (docs/cluster.md). A user's RAY_worker_niceness wins;
        # a cluster started with `ray start` takes it from that command's environment.
        os.environ.setdefault("RAY_worker_niceness", str(WORKER_NICENESS))
        ray.init(num_cpus=max(1, int(workers)), include_dashboard=False, runtime_env=env, log_to_driver=False)
    atexit.register(ray.shutdown)


def _crash_types():
    ex = ray.exceptions
    return tuple(getattr(ex, n) for n in ("WorkerCrashedError", "NodeDiedError", "OutOfMemoryError",
                                           "ObjectLostError", "OwnerDiedError", "LocalRayletDiedError")
                 if hasattr(ex, n))


class RayExecutor:
    """address: a running cluster ("127.0.0.1:6379", "ray://...", "auto"); None: RAY_ADDRESS, or
    else a local Ray instance with `workers` CPUs started here (and stopped by close())."""

    def __init__(self, workers: int = 2, address: str | None = None, initializer=None,
                 tasks_per_worker: int | None = TASKS_PER_WORKER, retries: int = 1,
                 on_lost: Callable | None = None, expected_weights=()):
        require_ray()
        self._init, self._retries, self._on_lost = initializer, int(retries), on_lost
        self._expected = [(str(p), s) for p, s in expected_weights]
        connect(workers, address)
        self._remote = ray.remote(num_cpus=1, max_retries=0,
                                  max_calls=tasks_per_worker or 0)(_task)
        self._pending: dict = {}

    def _lost(self, item, reason: str):
        if self._on_lost is None:
            raise WorkerLost(item, reason)
        return self._on_lost(item, reason)

    def map_unordered(self, fn, items):
        fn_ref = ray.put(fn)  # once, not with every task
        token = uuid.uuid4().hex
        submit = lambda item: self._remote.remote(fn_ref, item, self._init, self._expected, token)  # noqa: E731
        crashes = _crash_types()
        self._pending = {}
        for item in items:
            self._pending[submit(item)] = (item, 0)
        try:
            while self._pending:
                ready, _ = ray.wait(list(self._pending), num_returns=1)
                ref = ready[0]
                item, tries = self._pending.pop(ref)
                try:
                    result = ray.get(ref)
                except crashes as e:  # the worker (or its node) died with the item
                    if tries < self._retries:
                        self._pending[submit(item)] = (item, tries + 1)
                        continue
                    yield self._lost(item, f"worker {type(e).__name__}: {_first_line(e)} (tried {tries + 1} times)")
                    continue
                except RayTaskError as e:
                    cause = getattr(e, "cause", None)
                    if isinstance(cause, NodeWeightsError):  # wrong node, not a wrong trial: stop
                        raise NodeWeightsError(str(cause)) from None
                    if isinstance(cause, crashes):
                        if tries < self._retries:
                            self._pending[submit(item)] = (item, tries + 1)
                            continue
                        yield self._lost(item, f"worker {type(cause).__name__} (tried {tries + 1} times)")
                        continue
                    what = f"{type(cause).__name__}: {cause}" if cause is not None else _first_line(e)
                    yield self._lost(item, f"raised {what}")
                    continue
                yield result
        finally:
            self._cancel()

    def _cancel(self):
        for ref in list(self._pending):
            try:
                ray.cancel(ref, force=True)
            except Exception:
                pass
        self._pending = {}

    def close(self):
        self._cancel()  # the Ray connection (or local instance) stays for this process's next campaign


def _first_line(e) -> str:
    s = str(e).strip().splitlines()
    return s[0] if s else type(e).__name__
