"""Training data of the cost-to-go network (the poster's "Approach" and "Dataset" panels).

Each scene: one object (35 %) or clutter of 2-6 (catalogue objects at 0.85/1/1.15 scale and the
procedural shapes; 15 % of scenes use only held-out shapes: the object-wise test set), placed at
random on the table around the visuomotor workspace centre. IMAGES_PER_SCENE wrist-camera poses
above it: the hand straight down over a random object (+-5 cm), at a random yaw, the camera 12 to
42 cm above that object's top (the controller's range). Each image is 64x64 depth with the
RealSense-like noise, and carries OFFSETS_PER_IMAGE hand-frame offsets (x, y, θ): half uniform in
the action box (+-OFFSET_XY m, +-90 deg), half near true grasps, each labelled with the cost-to-go
of the hand pose it leads to (`grasping.costtogo`).

Layout: DIR/chunk_NNNNN.npz, each SCENES_PER_CHUNK scenes, arrays
    depth (n, 64, 64) float16 metres (0 = missing), offsets (n, K, 3), cost (n, K), hand (n, 3),
    camera_height (n,), scene (n,), unseen (n,) bool, test (n,) bool (image-wise held-out scenes)
Generation is seeded per chunk and resumable: finished chunks are kept. DIR/collection.json records
the seed, the command and the cost metric's version (`grasping.costtogo.METRIC_VERSION`); `load`
refuses labels of another version, and `relabel` rewrites them in place (the scenes are rebuilt from
the seed, the stored hands and offsets labelled anew; the images and offsets are those a fresh
generation writes, since neither depends on the metric).
"""

from __future__ import annotations

import json
import math
import io
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from drake_grasp.core.jobs import interruptible, map_jobs, write_files
from drake_grasp.core.scene import CATALOGUE_SCALES, SceneRenderer, object_pools, place_objects
from drake_grasp.visuomotor.cost import (
    METRIC_VERSION, compose, cost_to_go, object_top, relative, true_grasps, wrap_half_turn,
)
from drake_grasp.visuomotor.holdtruth import HoldChecked, hold_table_items
from drake_grasp.visuomotor.station import CAMERA_BEHIND_TCP, WORKSPACE_CENTER, visuomotor_scenario

IMAGES_PER_SCENE = 16
OFFSETS_PER_IMAGE = 10
SCENES_PER_CHUNK = 8
OFFSET_XY = 0.05
CAMERA_DISTANCE = (0.12, 0.42)
UNSEEN_FRACTION = 0.15
TEST_FRACTION = 0.1  # of the seen scenes, held out image-wise


def offset_box() -> np.ndarray:
    """(low, high) of the action box: x, y in metres, θ in radians."""
    return np.array([[-OFFSET_XY, -OFFSET_XY, -math.pi / 2], [OFFSET_XY, OFFSET_XY, math.pi / 2]])


def sample_offsets(rng, n: int) -> np.ndarray:
    lo, hi = offset_box()
    return rng.uniform(lo, hi, size=(n, 3))


def offsets_near_grasps(rng, hand, grasps, n: int) -> np.ndarray:
    """Offsets leading near true grasps (1 cm, 10 deg of noise), inside the action box; uniform
    where the scene has no grasp in reach."""
    lo, hi = offset_box()
    out = sample_offsets(rng, n)
    if len(grasps) == 0:
        return out
    rel = relative(hand, grasps)
    inside = np.all((rel[:, :2] >= lo[:2]) & (rel[:, :2] <= hi[:2]), axis=1)
    if not inside.any():
        return out
    rel = rel[inside]
    pick = rel[rng.integers(len(rel), size=n)]
    pick[:, :2] += rng.normal(0, 0.01, (n, 2))
    pick[:, 2] = wrap_half_turn(pick[:, 2] + rng.normal(0, math.radians(10), n))
    pick[:, :2] = np.clip(pick[:, :2], lo[:2], hi[:2])
    return pick


def hand_camera_pose(hand, tcp_z):
    """X_WC of the wrist camera for a downward hand at (x, y, θ) with the TCP at height tcp_z."""
    return RigidTransform(hand_rotation(hand[2]), [hand[0], hand[1], tcp_z + CAMERA_BEHIND_TCP])


def hand_rotation(theta: float):
    """R_WH of a downward hand whose closing axis (y) has yaw θ: columns x, y, z = approach (down)."""
    c, s = math.cos(theta), math.sin(theta)
    return RotationMatrix(np.array([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]]).T)


_W = {}


def _init(objects=(), object_sha256=None, holds=None):
    if object_sha256:
        from drake_grasp.core.library import check_object_hashes

        check_object_hashes(object_sha256)
    seen, unseen = object_pools(CATALOGUE_SCALES, objects)  # given objects: no unseen split
    _W["holds"] = holds  # HoldChecked, preloaded by the driver (no file is read here)
    sc = visuomotor_scenario()
    sc.workspace.center = list(WORKSPACE_CENTER)
    _W["seen"], _W["unseen"] = list(seen), list(unseen)
    # the wrist views' depth ends (z_far 1.5 m) above the parked objects: they need not be rendered
    _W["renderer"] = SceneRenderer({**seen, **unseen}, sc, render_parked=False)


def place_scene(rng, keys, n: int, renderer):
    half = 0.03 if n == 1 else 0.07
    return place_objects(rng, keys, n, renderer.pool, WORKSPACE_CENTER, half)


def scene_images(rng, placed, renderer, grasps, n_images: int, noise: bool = True) -> dict:
    K = OFFSETS_PER_IMAGE
    depth = np.zeros((n_images, 64, 64), np.float16)
    offsets = np.zeros((n_images, K, 3), np.float32)
    cost = np.zeros((n_images, K), np.float32)
    hands = np.zeros((n_images, 3), np.float32)
    heights = np.zeros(n_images, np.float32)
    renderer.show(placed)  # the objects once; only the camera moves between the views
    for j in range(n_images):
        target = placed[int(rng.integers(len(placed)))]
        c = target.X_WO[:2, 3] + np.clip(rng.normal(0, 0.025, 2), -OFFSET_XY, OFFSET_XY)
        hand = np.array([c[0], c[1], rng.uniform(-math.pi / 2, math.pi / 2)])
        dist = rng.uniform(*CAMERA_DISTANCE)

        tcp_z = object_top(target.model, target.X_WO) + dist - CAMERA_BEHIND_TCP
        d = renderer.render_depth(hand_camera_pose(hand, tcp_z), rng, noise=noise)  # no RGB: not stored
        o = np.vstack([sample_offsets(rng, K // 2), offsets_near_grasps(rng, hand, grasps.poses, K - K // 2)])
        depth[j] = np.where(np.isfinite(d), d, 0.0)
        offsets[j] = o
        cost[j] = cost_to_go(compose(hand, o), grasps.poses)
        hands[j] = hand
        heights[j] = tcp_z + CAMERA_BEHIND_TCP
    return {"depth": depth, "offsets": offsets, "cost": cost, "hand": hands, "camera_height": heights}


def _chunk(args):
    out, c, seed = args
    r = _W["renderer"]
    parts = []
    for s in range(c * SCENES_PER_CHUNK, (c + 1) * SCENES_PER_CHUNK):
        rng = np.random.default_rng([seed, s])
        unseen = rng.random() < UNSEEN_FRACTION and bool(_W["unseen"])  # none with given objects
        n = 1 if rng.random() < 0.35 else int(rng.integers(2, 7))
        placed = place_scene(rng, _W["unseen"] if unseen else _W["seen"], n, r)
        grasps = true_grasps([(p.model, p.X_WO) for p in placed], holds=_W["holds"])
        part = scene_images(rng, placed, r, grasps, IMAGES_PER_SCENE)
        m = IMAGES_PER_SCENE
        test = (not unseen) and (zlib.crc32(f"{seed}:{s}".encode()) % 1000) < TEST_FRACTION * 1000
        part.update(scene=np.full(m, s, np.int32), unseen=np.full(m, unseen), test=np.full(m, test))
        parts.append(part)
    data = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    data["metric_version"] = np.array(METRIC_VERSION)
    if _W["holds"] is not None:  # only then: a default chunk's arrays are as before
        data["hold_checked"] = np.array(True)
    return c, len(data["cost"]), save_chunk(out, c, data)


def save_chunk(out, c: int, data: dict):
    """Chunk c's arrays written to OUT/chunk_NNNNN.npz (through a temporary file: a chunk exists only
    when complete), or, out None (a Ray worker), returned as {name: npz bytes} for the driver to
    write with core.jobs.write_files (numpy's zip entries carry a fixed date: the same bytes either way)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **data)
    files = {f"chunk_{c:05d}.npz": buf.getvalue()}
    if out is None:
        return files
    write_files(out, files)
    return None


def run_chunks(fn, jobs, workers: int, init, initargs=(), executor: str = "local", address=None,
               expected_weights=(), jobs_per_worker: int | None = None):
    """fn(job) for every job, results as they come: in this process (workers <= 1), a local pool whose
    workers first run init(*initargs), or Ray tasks (core.jobs.map_jobs)."""
    return map_jobs(fn, jobs, workers, init, initargs, executor=executor, address=address,
                    expected_weights=expected_weights, jobs_per_worker=jobs_per_worker)


def chunks_kept(out: Path, chunks: int, what: str):
    """The message of an interrupted collection (core.jobs.interruptible): how many of its `chunks`
    chunks are in `out` (each whole; a rerun finishes)."""
    def kept():
        done = sum(1 for c in range(chunks) if (Path(out) / f"chunk_{c:05d}.npz").exists())
        return (f"interrupted: {done} of {chunks} chunks of {what} are in {out}; rerun the same command to finish "
                "(the finished ones are kept)")
    return kept


def read_collection(path, error=ValueError) -> dict:
    """A data folder's collection.json ({} where there is none yet); `error` naming the file if it
    is not JSON."""
    path = Path(path)
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise error(f"{path}: not JSON ({e})") from None


def check_hold_tables(holds_dir, objects=(), flag: str = "--holds", height: str = "executed") -> tuple[dict, HoldChecked]:
    """Before any work: every hold table the scenes of this pool need is in holds_dir (ValueError
    naming the folder, how many are missing and of which objects, and the command that builds
    them). Returns what the collection records of them, and the tables read into a HoldChecked
    for the workers. height: the tables' grasp height (`holds build --height`; "executed", the
    grasp as the trial's motion closes it, is the one studies/hold_truth.md adopted)."""
    from drake_grasp.core.holds import HoldTest, candidates, table_path

    seen, unseen = object_pools(CATALOGUE_SCALES, objects)
    d = Path(holds_dir)
    if not d.is_dir():
        raise ValueError(f"{flag} {holds_dir}: no such folder; build the tables: drake-grasp holds build visuomotor "
                         f"--out {holds_dir} --height {height}" + (" --objects " + " ".join(objects) if objects else ""))
    test = HoldTest()
    items = hold_table_items({**seen, **unseen}, height=height)
    missing = sorted({key for key, m, g, a in items if len(candidates(g, a)) and not table_path(d, m, g, a, test).exists()})
    if missing:
        shown = " ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
        raise ValueError(f"{flag} {holds_dir}: no hold tables for {len(missing)} of the pool's {len(seen) + len(unseen)} "
                         f"objects ({shown}); build them: drake-grasp holds build visuomotor --out {holds_dir} --height {height}"
                         + (" --objects " + " ".join(objects) if objects else ""))
    import hashlib

    h = hashlib.sha256()  # the tables' contents, as read: what decides the labels
    for name in sorted({table_path(d, m, g, a, test).name for _, m, g, a in items if len(candidates(g, a))}):
        h.update(name.encode() + (d / name).read_bytes())
    record = {"dir": str(holds_dir), "height": height, "tables": len(items), "sha256": h.hexdigest(),
              "test": test.as_config()}
    return record, HoldChecked(holds_dir, test=test, height=height).preload({**seen, **unseen})


def generate(out_dir, images: int, seed: int = 0, workers: int = 2, progress: bool = True, objects=(),
             executor: str = "local", address: str | None = None, holds_dir=None, hold_height: str = "executed",
             hold_check: tuple | None = None) -> dict:
    """Writes at least `images` images (whole chunks) and DIR/collection.json (seed, images: what
    model cards cite); resumable, with the same seed and objects only (ValueError naming the folder
    otherwise). `objects`: the scenes' objects (catalogue names or object library entries, in their
    rest poses; default the catalogue at three scales and the procedural shapes), with no unseen
    split. executor "ray": chunks made by Ray tasks and written here by this process (identical
    files). holds_dir: labels from the true grasps that held (HoldChecked; every table the pool
    needs must be there, checked first; hold_check: what check_hold_tables returned for these
    holds_dir, objects and hold_height, when the caller has already checked). Returns a summary
    with images/s."""
    out = Path(out_dir)
    per_chunk = SCENES_PER_CHUNK * IMAGES_PER_SCENE
    chunks = math.ceil(images / per_chunk)

    objects = tuple(objects or ())
    hashes = {}
    if objects:
        from drake_grasp.core.library import object_hashes

        hashes = object_hashes(objects)
    if holds_dir and hold_check is None:
        hold_check = check_hold_tables(holds_dir, objects, height=hold_height)
    holds, checked = hold_check if holds_dir else (None, None)
    out.mkdir(parents=True, exist_ok=True)  # after the checks: a refused call creates nothing
    mf = out / "collection.json"
    old = read_collection(mf)
    if old:
        if old.get("holds") != holds:
            raise ValueError(f"{mf}: collected with hold tables {old.get('holds')!r}, not {holds!r}; use another --out")
        if old.get("kind") != OFFLINE_KIND or old.get("seed") != seed:
            raise ValueError(f"{mf}: {old.get('kind')!r} data of seed {old.get('seed')!r}, not {OFFLINE_KIND!r} "
                             f"of seed {seed}; use another --out")
        if (old.get("objects"), old.get("object_sha256")) != ((list(objects), hashes) if objects else (None, None)):
            raise ValueError(f"{mf}: collected with objects {old.get('objects')!r} (hashes "
                             f"{old.get('object_sha256')!r}), not {list(objects) or None!r}; use another --out")
        check_metric(mf, old)
    n_images = max(chunks * per_chunk, int(old.get("images", 0)))
    command = f"drake-grasp dataset visuomotor --out {out_dir} --images {n_images} --seed {seed}"
    meta = {"kind": OFFLINE_KIND, "seed": seed, "images": n_images, "metric_version": METRIC_VERSION}
    if objects:  # only when set: a default collection's record is as before
        meta.update(objects=list(objects), object_sha256=hashes)
        command += " --objects " + " ".join(objects)
    if holds:
        meta["holds"] = holds
        command += f" --holds {holds_dir} --hold-height {hold_height}"
    meta["command"] = command
    mf.write_text(json.dumps(meta, indent=1) + "\n")
    todo = [c for c in range(chunks) if not (out / f"chunk_{c:05d}.npz").exists()]
    jobs = [(None if executor == "ray" else str(out), c, seed) for c in todo]
    t0 = time.perf_counter()
    written = 0
    results = run_chunks(_chunk, jobs, workers, _init, (objects, hashes, checked), executor, address)
    for k, (_, n, files) in enumerate(interruptible(results, chunks_kept(out, chunks, "images")), 1):
        if files:
            write_files(out, files)
        written += n
        if progress:
            rate = written / (time.perf_counter() - t0)
            sys.stderr.write(f"\rdataset visuomotor: {k}/{len(jobs)} chunks, {written} images, {rate:.0f} images/s, "
                             f"eta {(len(jobs) - k) * per_chunk / rate:.0f} s   ")
            sys.stderr.flush()
    if progress and jobs:
        sys.stderr.write("\n")
    wall = time.perf_counter() - t0
    return {"out": str(out), "images": chunks * per_chunk, "written": written, "wall_s": wall,
            "images_per_s": written / wall if wall > 0 and written else None, "seed": seed}


OFFLINE_KIND = "visuomotor offline"
# relabel: the median cost of a chunk's offsets drawn near true grasps, at most (1.1-1.3 cm where the
# scenes rebuilt match, 3.3-4.9 cm measured with another seed's)
NEAR_COST_LIMIT = 0.022


def check_metric(path, collection: dict) -> None:
    """ValueError naming the collection file if its labels are of another metric version than
    `grasping.costtogo.METRIC_VERSION` (a collection without the field is of version 1)."""
    v = collection.get("metric_version", 1)
    if v != METRIC_VERSION:
        fix = (f"relabel it: drake-grasp dataset visuomotor --relabel --out {Path(path).parent}"
               if collection.get("kind") == OFFLINE_KIND else "collect it again into another folder")
        raise ValueError(f"{path}: labels of cost metric version {v}, not {METRIC_VERSION}; {fix}")


def _relabel_chunk(args):
    path, seed = args
    z = dict(np.load(path))
    checked = _W["holds"] is not None
    if int(z.get("metric_version", 1)) == METRIC_VERSION and bool(z.get("hold_checked", False)) == checked:
        return path, None
    r = _W["renderer"]
    cost = np.zeros_like(z["cost"])
    check = np.zeros_like(z["cost"])  # against every true grasp: did the scenes rebuild as generated?
    for s in np.unique(z["scene"]):
        rng = np.random.default_rng([seed, int(s)])  # the draws of _chunk, up to the placement
        unseen = rng.random() < UNSEEN_FRACTION and bool(_W["unseen"])  # none with given objects
        n = 1 if rng.random() < 0.35 else int(rng.integers(2, 7))
        placed = place_scene(rng, _W["unseen"] if unseen else _W["seen"], n, r)
        scene = [(p.model, p.X_WO) for p in placed]
        every = true_grasps(scene).poses
        poses = true_grasps(scene, holds=_W["holds"]).poses if checked else every
        for j in np.nonzero(z["scene"] == s)[0]:
            hands = compose(z["hand"][j].astype(float), z["offsets"][j].astype(float))
            cost[j] = cost_to_go(hands, poses)
            check[j] = cost_to_go(hands, every)
    near = float(np.median(check[:, OFFSETS_PER_IMAGE // 2:]))
    if near > NEAR_COST_LIMIT:
        raise ValueError(f"{path}: the scenes rebuilt from seed {seed} do not match the chunk (the offsets drawn "
                         f"near true grasps cost {near * 100:.1f} cm in the median); generate the data again")
    z["cost"], z["metric_version"] = cost, np.array(METRIC_VERSION)
    z.pop("hold_checked", None)
    if checked:
        z["hold_checked"] = np.array(True)
    tmp = Path(path).with_name(f".{Path(path).stem}.tmp.npz")
    np.savez_compressed(tmp, **z)
    tmp.rename(path)  # chunk by chunk: an interrupted relabel resumes where it stopped
    return path, near


def relabel(out_dir, workers: int = 2, progress: bool = True, holds_dir=None, hold_height: str = "executed") -> dict:
    """Rewrites the cost labels of an offline data folder with the current metric, in place and
    resumably; collection.json records the new version when every chunk has it. holds_dir: from
    the true grasps that held (checked first, as generate); without it, from every true grasp (a
    hold-checked folder is relabelled back). ValueError naming the folder or the chunk where it
    cannot."""
    out = Path(out_dir)
    mf = out / "collection.json"
    meta = read_collection(mf)
    if meta.get("kind") != OFFLINE_KIND:
        raise ValueError(f"{mf}: not an offline visuomotor collection ({meta.get('kind')!r}); only those can be "
                         "relabelled")
    files = sorted(out.glob("chunk_*.npz"))
    if not files:
        raise ValueError(f"{out}: no chunk_*.npz files to relabel")
    objects = tuple(meta.get("objects") or ())
    holds, checked = check_hold_tables(holds_dir, objects, height=hold_height) if holds_dir else (None, None)
    t0 = time.perf_counter()
    done = 0
    init_args = (objects, meta.get("object_sha256") or {}, checked)
    for k, (_, near) in enumerate(run_chunks(_relabel_chunk, [(str(f), meta["seed"]) for f in files], workers,
                                             _init, init_args), 1):
        done += near is not None
        if progress:
            sys.stderr.write(f"\rdataset visuomotor --relabel: {k}/{len(files)} chunks   ")
            sys.stderr.flush()
    if progress:
        sys.stderr.write("\n")
    meta["metric_version"] = METRIC_VERSION
    meta.pop("holds", None)
    if holds:  # the data is now what generating it with --holds writes
        meta["holds"] = holds
    if meta.get("command"):
        meta["command"] = meta["command"].split(" --holds ")[0] + (
            f" --holds {holds_dir} --hold-height {hold_height}" if holds else "")
    mf.write_text(json.dumps(meta, indent=1) + "\n")
    return {"out": str(out), "chunks": len(files), "relabelled": done, "metric_version": METRIC_VERSION,
            "wall_s": time.perf_counter() - t0}


@dataclass
class CostToGoData:
    depth: np.ndarray
    offsets: np.ndarray
    cost: np.ndarray
    unseen: np.ndarray
    test: np.ndarray
    camera_height: np.ndarray

    def subset(self, mask) -> "CostToGoData":
        return CostToGoData(self.depth[mask], self.offsets[mask], self.cost[mask], self.unseen[mask], self.test[mask],
                            self.camera_height[mask])

    def __len__(self):
        return len(self.cost)

    @staticmethod
    def concat(parts: list["CostToGoData"]) -> "CostToGoData":
        return CostToGoData(*(np.concatenate([getattr(p, k) for p in parts])
                              for k in ("depth", "offsets", "cost", "unseen", "test", "camera_height")))


def load(data_dir) -> CostToGoData:
    d = Path(data_dir)
    files = sorted(d.glob("chunk_*.npz"))
    if not files:
        raise ValueError(f"{d}: no chunk_*.npz files (make them with `drake-grasp dataset visuomotor --out {d}`)")
    collection = read_collection(d / "collection.json")
    if collection:
        check_metric(d / "collection.json", collection)
    parts = {k: [] for k in ("depth", "offsets", "cost", "unseen", "test", "camera_height")}
    for f in files:
        try:
            z = np.load(f)
            for k in parts:
                parts[k].append(z[k])
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"{f}: not a visuomotor data chunk ({e})") from None
    return CostToGoData(**{k: np.concatenate(v) for k, v in parts.items()})
