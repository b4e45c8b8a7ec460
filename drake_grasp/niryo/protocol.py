"""The Niryo protocol as a seeded, resumable campaign: 5 objects x their catalogue poses x 3 GDPs
x 7 trials (the source's), each trial's seed derived from the campaign seed and the trial's key,
so the same trial gets the same seed in any order, after any interruption."""

from __future__ import annotations

import dataclasses
import functools
import traceback
import zlib
from pathlib import Path

from drake_grasp.core.objects import get_object
from drake_grasp.core.paths import DEFAULT_GRCONVNET
from drake_grasp.core.store import run_stored_campaign
from drake_grasp.niryo.trial import DEFAULT_TRIAL, default_model, run_niryo_trial, TrialConfig, TrialSpec

CAMPAIGN = "niryo"
GDPS = ("perpendicular", "right", "left")


def trial_seed(seed: int, key: str) -> int:
    return zlib.crc32(f"{seed}:{key}".encode()) & 0x7FFFFFFF


def niryo_specs(objects, poses: int, gdps, trials: int, seed: int, approach: str = "vertical",
                detector: str = "grconvnet") -> list[TrialSpec]:
    specs = []
    for obj in objects:
        n_poses = min(poses, len(get_object(obj).rest_poses))
        for pose in range(n_poses):
            for gdp in gdps:
                for t in range(trials):
                    key = TrialSpec(obj, pose, gdp, t, 0, approach).key
                    specs.append(TrialSpec(obj, pose, gdp, t, trial_seed(seed, key), approach, detector))
    return specs


_IMAGES = {}  # this worker's settings: the images folder and the TrialConfig of its campaign


def _init_worker(images_dir=None, trial: TrialConfig | None = None, weights=None, grconvnet: bool = True):
    """Per worker process (and before each pooled trial: idempotent): one torch thread, and, for
    trials that run GR-ConvNet (`grconvnet`), the model (the shipped weights, or the campaign's
    `weights`) loaded and warmed up here so that no trial pays the first call's cost; another
    detector's trials never load it."""
    import torch

    torch.set_num_threads(1)
    _IMAGES["dir"] = images_dir
    _IMAGES["trial"] = trial or DEFAULT_TRIAL
    _IMAGES["weights"] = weights
    if grconvnet:
        default_model(weights=weights)


def run_spec(spec: TrialSpec) -> tuple[dict, dict]:
    """Worker entry: (spec, record) as plain dicts; a crash becomes a record with its reason."""
    image = None
    if _IMAGES.get("dir"):
        image = str(Path(_IMAGES["dir"]) / f"{spec.key.replace('/', '_')}.png")
    try:
        model = default_model(weights=_IMAGES.get("weights")) if spec.detector == "grconvnet" else None
        rec = run_niryo_trial(spec, model=model, image_out=image, config=_IMAGES.get("trial")).to_dict()
    except Exception as e:  # a bug, not a stage failure: keep it visible in the results
        rec = {"key": spec.key, "object": spec.object, "pose": str(spec.pose), "pose_index": spec.pose, "gdp": spec.gdp,
               "trial": spec.trial, "seed": spec.seed, "success": False, "completed": False,
               "failure": f"error: {type(e).__name__}: {e}", "traceback": traceback.format_exc(limit=5)}
    return dataclasses.asdict(spec), rec


def run_campaign(specs: list[TrialSpec], out_dir, workers: int = 2, resume: bool = False, config: dict | None = None,
                 images: bool = False, progress: bool = True, retry_errors: bool = False,
                 campaign: str = CAMPAIGN, trial: TrialConfig | None = None, executor: str = "local",
                 address: str | None = None, weights=None) -> list[dict]:
    """workers >= 1: worker processes (one for a serial run; recycled, so memory stays flat);
    0: in this process (tests, debugging). trial: the trials' variation, calibration fallback, crop
    and decoder ranking (DEFAULT_TRIAL), recorded in the campaign config under "trial" (without the
    ranking when no spec runs GR-ConvNet). executor "ray": Ray tasks on
    the cluster at `address` (run_stored_campaign); each node first checks GR-ConvNet's weights
    against the config's grconvnet_sha256."""
    trial = trial or DEFAULT_TRIAL
    grconvnet = not specs or any(s.detector == "grconvnet" for s in specs)
    config = {**(config or {}), "trial": trial.as_config(grconvnet)}
    images_dir = str(Path(out_dir) / "images") if images else None
    weights = str(weights) if weights else None
    fn = run_spec if workers <= 0 else functools.partial(_run_with_images, images_dir, trial, weights)
    sha = config.get("grconvnet_sha256")
    # a campaign of another detector never runs GR-ConvNet: stores written before its config left
    # the network's SHA-256 out recorded one, which must not keep them from resuming (the stored
    # value is dropped when they do)
    growable = ("trials",) if grconvnet else ("trials", "grconvnet_sha256")
    return run_stored_campaign(out_dir, campaign, config, specs, fn, workers, resume, progress,
                               serial_init=lambda: _init_worker(images_dir, trial, weights, grconvnet), retry_errors=retry_errors,
                               executor=executor, address=address, growable=growable,
                               expected_weights=[(weights or str(DEFAULT_GRCONVNET), sha)] if sha else ())


def _run_with_images(images_dir, trial, weights, spec):
    _init_worker(images_dir, trial, weights, spec.detector == "grconvnet")
    return run_spec(spec)
