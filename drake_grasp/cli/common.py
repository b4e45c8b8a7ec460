"""What every sub-command shares: the --json line, number formatting, the one error path."""

from __future__ import annotations

import json

from drake_grasp.core.errors import DrakeGraspError


class UsageError(DrakeGraspError):
    """A flag or its value is wrong (the message names the flag and the value)."""


def _emit(args, summary: dict) -> None:
    if getattr(args, "json", False):
        print(json.dumps(summary))


def fmt(v):
    return "n/a" if v is None else f"{v:.1f}"
