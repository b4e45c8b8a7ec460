"""The results store: one SQLite row per finished trial, committed when the trial ends, so an
interrupted campaign loses nothing and `--resume` skips what is done.

Table trials(campaign, key, spec JSON, record JSON, finished_at); (campaign, key) is unique.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import sqlite3
import sys
import time
from pathlib import Path

from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.executor import LocalPoolExecutor, SerialExecutor, sigterm_as_interrupt

SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    campaign TEXT NOT NULL,
    key TEXT NOT NULL,
    spec TEXT NOT NULL,
    record TEXT NOT NULL,
    finished_at REAL NOT NULL,
    PRIMARY KEY (campaign, key)
);
CREATE TABLE IF NOT EXISTS campaigns (
    campaign TEXT PRIMARY KEY,
    config TEXT NOT NULL,
    created_at REAL NOT NULL
);
"""


class StoreError(DrakeGraspError, RuntimeError):
    """A results folder or database that cannot be used as asked (the message names it)."""


def writable_folder(path, label: str, error: type[Exception] = StoreError) -> Path:
    """PATH as a folder this process can write into, created (with its parents) where missing,
    checked before any work; otherwise `error` with one line "LABEL PATH: what is wrong". The one
    check behind the CLI's --out folders (cli.common.output_folder) and every campaign's folder."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise error(f"{label} {p}: is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise error(f"{label} {p}: cannot create the folder ({e.strerror})") from None
    if not os.access(p, os.W_OK):
        raise error(f"{label} {p}: the folder is not writable")
    return p


class Interrupted(DrakeGraspError):
    """A campaign stopped by SIGINT or SIGTERM: every finished trial is stored.

    `stored`, `total`, `campaign` and `out` say what is kept, for a caller (such as the visuomotor
    protocol, which always resumes) that words the way on differently from the message."""

    def __init__(self, message: str, stored: int = 0, total: int = 0, campaign: str = "", out=None):
        super().__init__(message)
        self.stored, self.total, self.campaign, self.out = stored, total, campaign, out


def _as_stored(config: dict) -> dict:
    """`config` as the store gives it back (through JSON), for comparing with a stored one."""
    return json.loads(json.dumps(config, sort_keys=True))


def config_differences(old: dict, new: dict, prefix: str = "") -> list[str]:
    """'key: old -> new' for every (nested) key whose value differs between two configs."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "(absent)"), new.get(k, "(absent)")
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}: {json.dumps(a)} -> {json.dumps(b)}")
    return out


class ResultsStore:
    """`readonly`: for reading a store that may not be writable (plots, reports); the schema is
    then not created and every write fails."""

    def __init__(self, path, readonly: bool = False):
        self.path = Path(path)
        if self.path.is_dir():
            raise StoreError(f"{self.path}: is a folder, not a results database")
        if self.path.exists() and self.path.stat().st_size == 0:
            raise StoreError(f"{self.path}: is empty (0 bytes), not a results database; remove it to start over")
        if readonly and not self.path.exists():
            raise StoreError(f"{self.path}: no results database")
        try:
            if readonly:
                self._db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True)
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._db = sqlite3.connect(str(self.path))
                self._db.executescript(SCHEMA)
            check = self._db.execute("PRAGMA quick_check").fetchone()[0]
            if check != "ok":
                raise sqlite3.DatabaseError(check)
            tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not {"trials", "campaigns"} <= tables:
                raise sqlite3.DatabaseError("no trials/campaigns tables")
        except (sqlite3.DatabaseError, OSError) as e:
            raise StoreError(f"{self.path}: not a usable results database ({e})") from None

    def check_writable(self) -> None:
        """Fails now, before any trial runs, where a write would fail after the first trial."""
        try:
            with self._db:  # a real write (the header's user version, unchanged)
                v = self._db.execute("PRAGMA user_version").fetchone()[0]
                self._db.execute(f"PRAGMA user_version = {int(v)}")
        except sqlite3.OperationalError as e:
            raise StoreError(f"{self.path}: cannot be written ({e}); choose another --out") from None

    def close(self):
        self._db.close()

    @contextlib.contextmanager
    def write_ahead(self):
        """While a campaign runs: SQLite's write-ahead log with synchronous=NORMAL. A trial's commit
        appends to OUT/results.sqlite-wal without an fsync (measured 0.07 ms a record against 1-18 ms
        for the rollback journal's fsync on a busy disk: benchmarks/ray_throughput.py), and it still
        survives the driver's death (the log is in the file system; the next open replays it); only a
        power cut mid-campaign could lose the last commits. At the end the log is folded back into
        the database and the file returns to the rollback journal, so a finished store is one
        self-contained file again (read-only readers, copies and commits to git need nothing else)."""
        try:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
        except sqlite3.OperationalError:  # a database it cannot write: check_writable says so next
            pass
        try:
            yield
        finally:
            try:
                self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
                self._db.execute("PRAGMA journal_mode=DELETE")
                self._db.execute("PRAGMA synchronous=FULL")
            except sqlite3.OperationalError:  # another reader holds the log: it is folded back at its close
                pass

    def register(self, campaign: str, config: dict, growable=()) -> dict:
        """Records the campaign's config; an existing campaign must have the same config, except
        for the `growable` keys (e.g. the number of trials: each trial's seed comes from its key, so
        a campaign can grow), whose stored value is then updated. A refusal names each key that
        differs, with the stored and the new value."""
        row = self._db.execute("SELECT config FROM campaigns WHERE campaign = ?", (campaign,)).fetchone()
        if row is None:
            with self._db:
                self._db.execute("INSERT INTO campaigns VALUES (?, ?, ?)",
                                 (campaign, json.dumps(config, sort_keys=True), time.time()))
            return config
        old, new = json.loads(row[0]), _as_stored(config)
        if old == new:
            return old
        fixed = {k: v for k, v in old.items() if k not in growable}
        if fixed != {k: v for k, v in new.items() if k not in growable}:
            diff = config_differences(fixed, {k: v for k, v in new.items() if k not in growable})
            raise StoreError(f"{self.path}: campaign {campaign!r} was run with another configuration: "
                             f"{'; '.join(diff)}; use the same options or a new --out folder")
        with self._db:
            self._db.execute("UPDATE campaigns SET config = ? WHERE campaign = ?", (json.dumps(new, sort_keys=True), campaign))
        return new

    def done_keys(self, campaign: str) -> set:
        return {r[0] for r in self._db.execute("SELECT key FROM trials WHERE campaign = ?", (campaign,))}

    def error_keys(self, campaign: str) -> set:
        """Keys of the campaign's trials whose record is an error (failure "error: ...")."""
        rows = self._db.execute("SELECT key, record FROM trials WHERE campaign = ?", (campaign,))
        return {k for k, r in rows if str(json.loads(r).get("failure") or "").startswith("error")}

    def add(self, campaign: str, key: str, spec: dict, record: dict) -> None:
        with self._db:  # one transaction per trial: committed when the trial ends
            self._db.execute("INSERT OR REPLACE INTO trials VALUES (?, ?, ?, ?, ?)",
                             (campaign, key, json.dumps(spec), json.dumps(record), time.time()))

    def records(self, campaign: str | None = None) -> list[dict]:
        q = "SELECT record FROM trials" + (" WHERE campaign = ?" if campaign else "") + " ORDER BY key"
        return [json.loads(r[0]) for r in self._db.execute(q, (campaign,) if campaign else ())]

    def config(self, campaign: str) -> dict | None:
        row = self._db.execute("SELECT config FROM campaigns WHERE campaign = ?", (campaign,)).fetchone()
        return None if row is None else json.loads(row[0])

    def campaigns(self, with_trials: bool = False) -> list[str]:
        """The registered campaigns, oldest first; with_trials: only those with a stored trial (a run
        stopped right after registering its next campaign leaves one with none, which has no rate)."""
        q = "SELECT campaign FROM campaigns"
        if with_trials:
            q += " WHERE EXISTS (SELECT 1 FROM trials WHERE trials.campaign = campaigns.campaign)"
        return [r[0] for r in self._db.execute(q + " ORDER BY created_at")]

    def created_at(self) -> dict:
        """{campaign: the time it was registered (seconds since the epoch)}."""
        return dict(self._db.execute("SELECT campaign, created_at FROM campaigns"))

    def rows(self, campaign: str) -> list[tuple]:
        """The campaign's stored rows (key, spec JSON, record JSON, finished_at), as stored."""
        return list(self._db.execute("SELECT key, spec, record, finished_at FROM trials WHERE campaign = ? ORDER BY key",
                                     (campaign,)))

    def add_rows(self, campaign: str, rows) -> int:
        """Adds rows of `rows()`'s form whose key the campaign lacks (stored trials are kept); returns
        how many were added."""
        with self._db:
            before = self._db.total_changes
            self._db.executemany("INSERT OR IGNORE INTO trials VALUES (?, ?, ?, ?, ?)",
                                 [(campaign, *r) for r in rows])
            return self._db.total_changes - before


def reuse_campaign(src_dir, store: ResultsStore, name: str, config: dict, keys) -> int:
    """Copies into `store` the trials (of `keys`) that the results folder `src_dir` holds of
    campaign `name`, if src_dir recorded that campaign with exactly `config` (the same options and
    code versions, so the same trials); returns how many were copied: 0 when src_dir lacks the
    campaign or ran it otherwise. `store` must have registered the campaign with `config`."""
    path = Path(src_dir) / "results.sqlite"
    if not path.is_file():
        raise StoreError(f"{path}: no results database to reuse campaigns from")
    src = ResultsStore(path, readonly=True)
    try:
        if src.config(name) != _as_stored(config):
            return 0
        keys = set(keys)
        return store.add_rows(name, [r for r in src.rows(name) if r[0] in keys])
    finally:
        src.close()


class FolderLock:
    """An exclusive lock on a campaign folder (OUT/.lock, with the holder's pid): a second process
    writing the same folder is refused instead of running every trial twice."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / ".lock"
        self._f = None

    def __enter__(self):
        self._f = open(self.path, "a+")
        try:
            fcntl.flock(self._f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._f.seek(0)
            holder = self._f.read().strip() or "?"
            self._f.close()
            raise StoreError(f"{self.path.parent}: another process (pid {holder}) is running a campaign into this "
                             "folder; wait for it to finish or choose another --out") from None
        self._f.seek(0)
        self._f.truncate()
        self._f.write(str(os.getpid()))
        self._f.flush()
        return self

    def __exit__(self, *exc):
        self._f.close()  # the lock goes with the descriptor
        self.path.unlink(missing_ok=True)


def error_record(spec, reason: str) -> tuple[dict, dict]:
    """(spec dict, record) of a trial that could not be run to its end (its worker died, or the
    trial raised): an error record with the reason, kept visible in the results."""
    d = (spec.as_dict() if hasattr(spec, "as_dict") else
         dataclasses.asdict(spec) if dataclasses.is_dataclass(spec) else dict(vars(spec)))
    return d, {"key": spec.key, **d, "success": False, "completed": False, "failure": f"error: {reason}"}


def run_stored_campaign(out_dir, name: str, config: dict, specs: list, fn, workers: int = 2, resume: bool = False,
                        progress: bool = True, serial_init=None, retry_errors: bool = False,
                        reuse=(), growable=("trials",), worker_init=None, executor: str = "local",
                        address: str | None = None, expected_weights=()) -> list[dict]:
    """Runs the specs (each with a .key) not yet in OUT/results.sqlite under campaign `name` through
    `fn(spec) -> (spec dict, record dict)`, storing each record as it finishes; returns the records
    of `specs`. Refuses a folder that already holds trials of the campaign unless `resume`, and a
    resume with another config (naming the keys that differ; `growable` keys may differ: a
    campaign grows). Checks the folder, the database and its lock before any trial runs.
    workers >= 1: that many worker processes, recycled against pydrake's leak (one for a serial
    run, so its memory stays flat); a worker that dies mid-trial has its trial run once more on a
    fresh one, then stored as an error naming the signal or exit code. workers 0: in this process
    (tests, debugging; serial_init is called once first; it grows ~10 MB a visuomotor trial).
    retry_errors: with resume, the stored trials whose record is an error are run again.
    SIGINT / SIGTERM: the workers are stopped, nothing partial is stored, and Interrupted says how
    many trials are stored.
    executor "ray" (workers >= 1): the trials run as Ray tasks on the cluster at `address` (or
    RAY_ADDRESS; neither: a local Ray instance with `workers` CPUs), with the same recycling, retry
    and error records; `expected_weights` [(path, sha256)] is checked on every node first."""
    if executor not in ("local", "ray"):
        raise ValueError(f"executor must be 'local' or 'ray', not {executor!r}")
    out = writable_folder(out_dir, "campaign folder")
    with FolderLock(out):
        store = ResultsStore(out / "results.sqlite")
        try:
            with store.write_ahead():
                return _run(store, out, name, config, specs, fn, workers, resume, progress, serial_init,
                            retry_errors, reuse, growable, worker_init, executor, address, expected_weights)
        finally:
            store.close()


def _run(store, out, name, config, specs, fn, workers, resume, progress, serial_init, retry_errors, reuse,
         growable, worker_init, executor="local", address=None, expected_weights=()):
    store.check_writable()
    done = store.done_keys(name)
    if done and not resume:
        raise StoreError(f"{out}: campaign {name} has {len(done)} trials already; pass --resume to continue, "
                         "or choose another --out")
    store.register(name, config, growable)
    for src in reuse:
        n = reuse_campaign(src, store, name, config, {s.key for s in specs})
        if progress and n:
            sys.stderr.write(f"{name}: {n} trials reused from {src}\n")
    done = store.done_keys(name)
    if retry_errors:
        done = done - store.error_keys(name)
    todo = [s for s in specs if s.key not in done]
    if progress and done:  # a resume says what it keeps and what it runs
        kept = len({s.key for s in specs} & done)
        sys.stderr.write(f"{name}: {kept} of {len(specs)} trials are stored in {out} and kept; running {len(todo)}"
                         + (f" (the {len(store.error_keys(name))} error trials again)" if retry_errors else "") + "\n")
    if not todo:  # every trial stored (or reused): no worker to start
        ex = SerialExecutor()
    elif workers <= 0:
        if serial_init:
            serial_init()
        ex = SerialExecutor()
    elif executor == "ray":
        from drake_grasp.core.executor_ray import RayExecutor  # ray stays optional

        ex = RayExecutor(workers, address=address, initializer=worker_init, expected_weights=expected_weights,
                         on_lost=lambda spec, reason: error_record(spec, reason))
    else:
        ex = LocalPoolExecutor(min(workers, len(todo)), initializer=worker_init,
                               on_lost=lambda spec, reason: error_record(spec, reason))
    t0 = time.perf_counter()
    k = 0
    try:
        with sigterm_as_interrupt():
            for k, (spec, rec) in enumerate(ex.map_unordered(fn, todo), 1):
                store.add(name, rec["key"], spec, rec)
                if progress:
                    el = time.perf_counter() - t0
                    sys.stderr.write(f"\r{name}: trials {len(done) + k}/{len(specs)} ({k / el:.2f}/s, "
                                     f"eta {(len(todo) - k) * el / k:.0f} s)   ")
                    sys.stderr.flush()
    except KeyboardInterrupt:
        ex.close()
        stored = len(store.done_keys(name))
        if progress:
            sys.stderr.write("\n")
        raise Interrupted(f"interrupted: {stored} of {len(specs)} trials of {name} are stored in {out}; "
                          "rerun the same command with --resume to finish",
                          stored=stored, total=len(specs), campaign=name, out=out) from None
    finally:
        ex.close()
    if progress and todo:
        sys.stderr.write("\n")
    keys = {s.key for s in specs}
    return [r for r in store.records(name) if r["key"] in keys]
