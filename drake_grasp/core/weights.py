"""Weights files: what results driven by them cite."""

from __future__ import annotations

import hashlib
from pathlib import Path


def weights_sha256(path) -> str:
    """The first 16 hex digits of the SHA-256 of a weights file: what results driven by it cite."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
