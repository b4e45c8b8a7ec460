"""On-policy training data of the cost-to-go network: a round of DAgger (Ross, Gordon and Bagnell
2011) on the closed loop.

The offline data (`dataset visuomotor`) show the network random views of random scenes. In closed
loop it is shown the views its own choices lead to, and there it errs in a way the offline data
seldom ask about: in clutter it predicts a grasp (cost ~1 cm) over a gap or an edge between two
objects whose true cost is 3-5 cm, and the hand goes there. Here the network runs the closed loop
(ctr) in physics trials, every image the controller is given is kept with the *actual* hand pose it
was taken from (the camera rides on the actual hand, not the believed one), and labelled as the
offline data are: OFFSETS_PER_IMAGE offsets, uniform in the action box and near true grasps, each
with the cost-to-go of the hand pose it leads to, against the scene's true grasps at that time
(after a clutter-moving push, the moved scene's). HARD_OFFSETS of them (0 in folders collected
before it) are the driving network's own favourites, the lowest predicted of HARD_POOL uniform
offsets: where the network is fooled (a gap between objects taken for a grasp) those are the poses
it would go to, and their labels say what they really cost (hard-negative mining).

Trials: clutter (50 %), clutter-moving (25 %) or single (25 %), motion noise on half, seeds from
(seed, trial); objects from `training_pool()`: the catalogue objects at the offline data's three
scales and the procedural *training* shapes, never the held-out shapes the experiments are run on.
The approach only is simulated (no grasp). Layout as `dataset visuomotor` (DIR/chunk_NNNNN.npz of
TRIALS_PER_CHUNK trials: `scene` is the trial, `unseen` False, `test` for TEST_FRACTION of the
trials), plus DIR/collection.json (the weights that drove the loop, seed, trials). Resumable:
finished chunks are kept, and a folder collected with other weights or seed is refused.
"""

from __future__ import annotations

import json
import math
import sys
import time
import zlib
from pathlib import Path

import numpy as np

from drake_grasp.core.executor import TASKS_PER_WORKER
from drake_grasp.core.jobs import interruptible, write_files
from drake_grasp.core.paths import ROOT
from drake_grasp.core.scene import CATALOGUE_SCALES, object_pools
from drake_grasp.core.weights import weights_sha256
from drake_grasp.visuomotor.config import PolicyConfig
from drake_grasp.visuomotor.cost import METRIC_VERSION, compose, cost_to_go
from drake_grasp.visuomotor.dataset import (
    OFFSETS_PER_IMAGE, TEST_FRACTION, chunks_kept, offsets_near_grasps, read_collection, run_chunks, sample_offsets,
    save_chunk,
)
from drake_grasp.visuomotor.policies import network_cost
from drake_grasp.visuomotor.station import CAMERA_BEHIND_TCP
from drake_grasp.visuomotor.trial import VisuomotorSpec, default_model, run_visuomotor_trial, trial_seed, weight_paths

SCENARIO_MIX = (("clutter", 0.5), ("clutter-moving", 0.25), ("single", 0.25))
NOISE_FRACTION = 0.5
TRIALS_PER_CHUNK = 4
ITERATIONS = 75
HARD_OFFSETS = 3  # of OFFSETS_PER_IMAGE: the driving network's lowest predicted (the rest: half uniform, half near grasps)
HARD_POOL = 256  # uniform offsets the hard ones are the lowest predicted of (the closed loop samples 256)
POLICY = PolicyConfig()  # the driving loop's policy (its turn cost and ensemble rule)

_W = {}


class CollectionError(ValueError):
    pass


def training_pool() -> dict:
    """The objects of the offline training data (seen shapes): catalogue objects at three scales and
    the procedural training shapes. Keys with "@" are placed in their catalogue rest poses."""
    seen, _ = object_pools(CATALOGUE_SCALES)
    return dict(seen)


def trial_plan(seed: int, trial: int) -> tuple[str, bool]:
    """(scenario, motion noise) of collection trial `trial`."""
    rng = np.random.default_rng([seed, trial, 5])
    names, weights = zip(*SCENARIO_MIX)
    scenario = names[int(rng.choice(len(names), p=np.asarray(weights) / sum(weights)))]
    return scenario, bool(rng.random() < NOISE_FRACTION)


def _init(weights):
    # torch in the collection's workers only: one thread each (the pool is the parallelism)
    import torch

    torch.set_num_threads(1)
    _W["model"] = default_model(weights, POLICY.ensemble)
    _W["pool"] = training_pool()


def collect_trial(seed: int, trial: int, model, pool) -> dict:
    """Runs one closed-loop approach; returns its labelled images (arrays as in the offline data)."""
    scenario, noise = trial_plan(seed, trial)
    spec = VisuomotorSpec(scenario, "ctr", trial, trial_seed(seed + 7919, scenario, trial), ITERATIONS, noise,
                          policy=POLICY)
    rng = np.random.default_rng([seed, trial, 9])
    rows = []
    K = OFFSETS_PER_IMAGE

    def observe(obs):
        hand, truth = obs.actual_hand[:3], obs.true_poses  # the camera rides on the actual hand
        n_uniform = (K - HARD_OFFSETS) // 2
        o = [sample_offsets(rng, n_uniform), offsets_near_grasps(rng, hand, truth, K - HARD_OFFSETS - n_uniform)]
        if HARD_OFFSETS:
            pool_o = sample_offsets(rng, HARD_POOL)
            raw = network_cost(model, obs.depth)(pool_o)  # as the controller costs them
            o.append(pool_o[np.argsort(raw + POLICY.turn_cost_m_per_rad * np.abs(pool_o[:, 2]))[:HARD_OFFSETS]])
        o = np.vstack(o)
        depth = obs.depth
        rows.append((np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float16), o.astype(np.float32),
                     cost_to_go(compose(hand, o), truth).astype(np.float32), hand.astype(np.float32),
                     float(obs.actual_hand[3] + CAMERA_BEHIND_TCP)))

    rec = run_visuomotor_trial(spec, model, pool=pool, observe=observe, approach_only=True)
    if not rows:
        return {}
    return {"depth": np.stack([r[0] for r in rows]), "offsets": np.stack([r[1] for r in rows]),
            "cost": np.stack([r[2] for r in rows]), "hand": np.stack([r[3] for r in rows]),
            "camera_height": np.array([r[4] for r in rows], np.float32),
            "final_distance_m": rec.final_distance_m}


def _chunk(args):
    out, c, seed = args
    parts, finals = [], []
    for t in range(c * TRIALS_PER_CHUNK, (c + 1) * TRIALS_PER_CHUNK):
        part = collect_trial(seed, t, _W["model"], _W["pool"])
        if not part:
            continue
        finals.append(part.pop("final_distance_m"))
        m = len(part["cost"])
        test = (zlib.crc32(f"onpolicy:{seed}:{t}".encode()) % 1000) < TEST_FRACTION * 1000
        part.update(scene=np.full(m, t, np.int32), unseen=np.zeros(m, bool), test=np.full(m, test))
        parts.append(part)
    if not parts:
        raise RuntimeError(f"on-policy chunk {c}: none of its approaches gave an image (each starts 45 cm above)")
    data = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return c, len(data["cost"]), finals, save_chunk(out, c, data)


def collect(out_dir, trials: int, weights, seed: int = 0, workers: int = 2, progress: bool = True,
            executor: str = "local", address: str | None = None) -> dict:
    """Runs `trials` closed-loop approaches (whole chunks) driven by `weights`; resumable. Returns a
    summary with images/s and the approaches' mean final distance to the closest true grasp.
    executor "ray": the approaches run as Ray tasks (each node checks its weights' SHA-256) and their
    chunks are written here by this process."""
    if trials < 1:
        raise CollectionError(f"trials must be >= 1, not {trials}")
    paths = weight_paths(weights)
    for w in paths:
        if not Path(w).is_file():
            raise CollectionError(f"weights file not found: {w}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    shas = [weights_sha256(w) for w in paths]
    # as a command names them: the project's own files relative to its root (the default pair is absolute)
    named = [str(Path(w).resolve().relative_to(ROOT)) if Path(w).resolve().is_relative_to(ROOT) else w for w in paths]
    meta = {"kind": "visuomotor on-policy", "weights": named[0] if len(named) == 1 else named,
            "weights_sha256": shas[0] if len(shas) == 1 else shas,
            "metric_version": METRIC_VERSION, "seed": seed, "iterations": ITERATIONS, "scenario_mix": dict(SCENARIO_MIX),
            "noise_fraction": NOISE_FRACTION, "hard_offsets": HARD_OFFSETS}
    if len(paths) > 1:
        meta["ensemble"] = POLICY.ensemble
    mf = out / "collection.json"
    old = read_collection(mf, CollectionError)
    if old:
        defaults = {"metric_version": 1, "hard_offsets": 0}  # folders collected before these keys
        for k in ("weights_sha256", "seed", "iterations", "metric_version", "hard_offsets"):
            if old.get(k, defaults.get(k)) != meta[k]:
                raise CollectionError(f"{mf}: collected with {k} {old.get(k)!r}, not {meta[k]!r}; use another --out")
    chunks = math.ceil(trials / TRIALS_PER_CHUNK)
    meta["trials"] = max(chunks * TRIALS_PER_CHUNK, int(old.get("trials", 0)))
    mf.write_text(json.dumps(meta, indent=1) + "\n")
    todo = [c for c in range(chunks) if not (out / f"chunk_{c:05d}.npz").exists()]
    jobs = [(None if executor == "ray" else str(out), c, seed) for c in todo]
    t0 = time.perf_counter()
    written, finals = 0, []
    # a chunk runs TRIALS_PER_CHUNK physics trials: its worker is recycled as a campaign's is
    results = run_chunks(_chunk, jobs, workers, _init, (paths,), executor, address,
                         expected_weights=list(zip(paths, shas)),
                         jobs_per_worker=max(1, TASKS_PER_WORKER // TRIALS_PER_CHUNK))
    for k, (_, n, f, files) in enumerate(interruptible(results, chunks_kept(out, chunks, "on-policy images")), 1):
        if files:
            write_files(out, files)
        written += n
        finals += [x for x in f if x is not None]
        if progress:
            el = time.perf_counter() - t0
            sys.stderr.write(f"\rdataset visuomotor --on-policy: {k}/{len(jobs)} chunks, {written} images, "
                             f"{written / el:.1f} images/s, eta {(len(jobs) - k) * el / k:.0f} s   ")
            sys.stderr.flush()
    if progress and jobs:
        sys.stderr.write("\n")
    wall = time.perf_counter() - t0
    return {"out": str(out), "trials": chunks * TRIALS_PER_CHUNK, "written": written, "wall_s": wall,
            "images_per_s": written / wall if wall > 0 and written else None, "seed": seed,
            "weights_sha256": meta["weights_sha256"],
            "mean_final_distance_m": float(np.mean(finals)) if finals else None}
