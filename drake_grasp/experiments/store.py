"""The results store: one SQLite row per finished trial, committed when the trial ends, so an
interrupted campaign loses nothing and `--resume` skips what is done.

Table trials(campaign, key, spec JSON, record JSON, finished_at); (campaign, key) is unique.
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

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
        if old != json.loads(json.dumps(config, sort_keys=True)):
            raise StoreError(f"{self.path}: campaign {campaign!r} was started with another configuration "
                             f"({old}); use a new --out folder or the same options")
        return old

    def done_keys(self, campaign: str) -> set:
        return {r[0] for r in self._db.execute("SELECT key FROM trials WHERE campaign = ?", (campaign,))}

    def add(self, campaign: str, key: str, spec: dict, record: dict) -> None:
        with self._db:  # one transaction per trial: committed when the trial ends
            self._db.execute("INSERT OR REPLACE INTO trials VALUES (?, ?, ?, ?, ?)",
                             (campaign, key, json.dumps(spec), json.dumps(record), time.time()))

    def records(self, campaign: str | None = None) -> list[dict]:
        q = "SELECT record FROM trials" + (" WHERE campaign = ?" if campaign else "") + " ORDER BY key"
        return [json.loads(r[0]) for r in self._db.execute(q, (campaign,) if campaign else ())]

    def campaigns(self) -> list[str]:
        return [r[0] for r in self._db.execute("SELECT campaign FROM campaigns ORDER BY created_at")]
