"""The results store: one SQLite row per finished trial, committed when the trial ends, so an
interrupted campaign loses nothing and `--resume` skips what is done.

Table trials(campaign, key, spec JSON, record JSON, finished_at); (campaign, key) is unique.
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path
from drake_grasp.core.executor import LocalPoolExecutor, SerialExecutor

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


class StoreError(RuntimeError):
    pass


def _as_stored(config: dict) -> dict:
    """`config` as the store gives it back (through JSON), for comparing with a stored one."""
    return json.loads(json.dumps(config, sort_keys=True))


class ResultsStore:
    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(str(self.path))
            self._db.executescript(SCHEMA)
        except sqlite3.DatabaseError as e:
            raise StoreError(f"{self.path}: not a usable results database ({e})") from None

    def close(self):
        self._db.close()

    def register(self, campaign: str, config: dict) -> dict:
        """Records the campaign's config; an existing campaign must have the same config."""
        row = self._db.execute("SELECT config FROM campaigns WHERE campaign = ?", (campaign,)).fetchone()
        if row is None:
            self._db.execute("INSERT INTO campaigns VALUES (?, ?, ?)", (campaign, json.dumps(config, sort_keys=True), time.time()))
            self._db.commit()
            return config
        old = json.loads(row[0])
        if old != _as_stored(config):
            raise StoreError(f"{self.path}: campaign {campaign!r} was started with another configuration "
                             f"({old}); use a new --out folder or the same options")
        return old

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

    def campaigns(self) -> list[str]:
        return [r[0] for r in self._db.execute("SELECT campaign FROM campaigns ORDER BY created_at")]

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
    src = ResultsStore(path)
    try:
        if src.config(name) != _as_stored(config):
            return 0
        keys = set(keys)
        return store.add_rows(name, [r for r in src.rows(name) if r[0] in keys])
    finally:
        src.close()


def run_stored_campaign(out_dir, name: str, config: dict, specs: list, fn, workers: int = 2, resume: bool = False,
                        progress: bool = True, serial_init=None, retry_errors: bool = False,
                        reuse=()) -> list[dict]:
    """Runs the specs (each with a .key) not yet in OUT/results.sqlite under campaign `name` through
    `fn(spec) -> (spec dict, record dict)`, storing each record as it finishes; returns the records
    of `specs`. Refuses a folder that already holds trials of the campaign unless `resume`, and a
    resume with another config. serial_init: called once before a serial (workers <= 1) run.
    retry_errors: with resume, the stored trials whose record is an error are run again (their new
    records replace the old).
    A serial run is in this process (tests, debugging): pydrake's leak (executor.TASKS_PER_WORKER)
    makes it grow by about 12 MB a visuomotor trial; long campaigns want the pool (workers >= 2)."""
    import sys
    import time


    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    store = ResultsStore(out / "results.sqlite")
    try:
        done = store.done_keys(name)
        if done and not resume:
            raise StoreError(f"{out}: campaign {name} has {len(done)} trials already; pass --resume to continue, "
                             "or choose another --out")
        store.register(name, config)
        for src in reuse:
            n = reuse_campaign(src, store, name, config, {s.key for s in specs})
            if progress and n:
                sys.stderr.write(f"{name}: {n} trials reused from {src}\n")
        done = store.done_keys(name)
        if retry_errors:
            done = done - store.error_keys(name)
        todo = [s for s in specs if s.key not in done]
        if workers <= 1 and serial_init:
            serial_init()
        # every trial stored (or reused): no worker pool to start
        ex = SerialExecutor() if workers <= 1 or not todo else LocalPoolExecutor(workers)
        t0 = time.perf_counter()
        for k, (spec, rec) in enumerate(ex.map_unordered(fn, todo), 1):
            store.add(name, rec["key"], spec, rec)
            if progress:
                el = time.perf_counter() - t0
                sys.stderr.write(f"\r{name}: trials {len(done) + k}/{len(specs)} ({k / el:.2f}/s, "
                                 f"eta {(len(todo) - k) * el / k:.0f} s)   ")
                sys.stderr.flush()
        ex.close()
        if progress and todo:
            sys.stderr.write("\n")
        keys = {s.key for s in specs}
        return [r for r in store.records(name) if r["key"] in keys]
    finally:
        store.close()
