"""The project's errors: one base class, so the command line can turn any of them into one line."""

from __future__ import annotations


class DrakeGraspError(Exception):
    """A problem with the user's input or files (named in the message), not a bug."""


class WeightsError(DrakeGraspError, RuntimeError):
    """A weights file (or the JSON beside it) is missing, unreadable or of another network."""
