"""What every sub-command shares: the --json line."""

from __future__ import annotations

import json


def _emit(args, summary: dict) -> None:
    if getattr(args, "json", False):
        print(json.dumps(summary))
