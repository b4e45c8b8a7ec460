"""Weights files: what results driven by them cite."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from drake_grasp.core.errors import WeightsError


def weights_sha256(path) -> str:
    """The first 16 hex digits of the SHA-256 of a weights file: what results driven by it cite."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def models_by_sha256(folder=None) -> dict:
    """{SHA-256 (weights_sha256): path} of the weights files (*.pt) in `folder` (default models/):
    how a stored campaign's SHA-256 finds the file that drove it. Files of the same content map to
    the first by name."""
    from drake_grasp.core.paths import MODELS_DIR

    by_sha = {}
    for f in sorted(Path(folder or MODELS_DIR).glob("*.pt")):
        by_sha.setdefault(weights_sha256(f), f)
    return by_sha


def _config_digest(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:16]


def pairing(path, config: dict) -> dict:
    """What the JSON beside a weights file records to tie the two: the state_dict file's SHA-256
    and that of the config it was trained with."""
    return {"weights_sha256": weights_sha256(path), "config_sha256": _config_digest(config)}


def check_pairing(path, meta: dict) -> None:
    """A JSON whose recorded hashes (`pairing`) do not match its weights file or its own config: the
    file was replaced or the config edited, and the network would not be the one trained. JSONs
    written before the hashes existed are accepted as they are."""
    path = Path(path)
    want = meta.get("weights_sha256")
    if want is not None and weights_sha256(path) != want:
        raise WeightsError(f"{path}: is not the weights file its {path.with_suffix('.json').name} was written "
                           f"for (SHA-256 {weights_sha256(path)}, the JSON records {want})")
    want = meta.get("config_sha256")
    if want is not None and _config_digest(meta.get("config", {})) != want:
        raise WeightsError(f"{path.with_suffix('.json')}: its config was edited after training (the network in "
                           f"{path.name} was trained with another); restore it, or retrain")
