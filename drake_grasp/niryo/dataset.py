"""The synthetic RGB-D grasp dataset for GR-ConvNet, written in the Cornell format, and its loader.

Each scene: 1-3 objects at random on the table (catalogue objects at 0.85/1/1.15 scale, and the
procedural shapes), seen from a camera 0.32-0.45 m away, tilted 0-40 degrees from vertical, at a
random azimuth and roll, with the RealSense-like depth noise. Ground truth comes from complete
geometry: every antipodal grasp of every object (3000 surface samples per object) that a gripper
approaching straight down or along the viewing ray can execute (fingers clear of the table and of
the other objects), projected to grasp rectangles.
About 15 % of scenes use only held-out procedural shapes ("unseen", the object-wise test set).

Files per sample, in folders 01, 02, ... of 100 samples (Cornell's layout):
    pcdNNNNr.png (RGB), pcdNNNNd.tiff (float32 depth, m), pcdNNNNcpos.txt, pcdNNNNcneg.txt,
    pcdNNNNcamera.json (intrinsics, X_WC, workspace-centre pixel, objects, split)
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from drake_grasp.core.antipodal import (FINGER_THICKNESS, FINGER_WIDTH, FINGERTIP_BEYOND_TCP, PALM_BEHIND_TCP,
                                       _finger_grid, grasps_in_world)
from drake_grasp.core.camera import CameraModel
from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.jobs import interruptible, map_jobs, write_files
from drake_grasp.core.scenario import Scenario
from drake_grasp.core.scene import CATALOGUE_SCALES, look_at, object_pools, place_objects, SceneRenderer
from drake_grasp.niryo.holds import GT_SURFACE_SAMPLES, grasp_set  # noqa: F401  (GT_SURFACE_SAMPLES re-exported)
from drake_grasp.niryo.rectangles import angle_difference, cornell_text, GraspRectangle, read_cornell, write_cornell

# Every executable antipodal grasp becomes a rectangle (None = no cap). The first dataset capped
# them at 30 per object: the other true grasps were then missing both from the training targets
# (taught as "no grasp") and from the Cornell metric (a correct grasp scored wrong); `relabel`
# rewrites an existing dataset's labels without rendering it again.
MAX_POSITIVES_PER_OBJECT = None
# A grasp is true when the pipeline can execute it: straight down through the detected point (the
# Niryo experiment's default, `--approach vertical`) or along the camera's optical axis
# (`--approach camera`). The first dataset labelled only the second; on tilted views that leaves
# unlabelled, for example, the half of a lying banana whose closing axis lies in the tilt plane.
APPROACHES = ("ray", "down")
SCALES = CATALOGUE_SCALES
PLACEMENT_HALF = 0.05


# ---- generation ------------------------------------------------------------------------------
_WORKER = {}


def _worker_init(objects=(), object_sha256=None, drops=None):
    if object_sha256:
        from drake_grasp.core.library import check_object_hashes

        check_object_hashes(object_sha256)
    seen, unseen = object_pools(SCALES, objects)
    _WORKER["seen"], _WORKER["unseen"] = list(seen), list(unseen)
    _WORKER["renderer"] = SceneRenderer({**seen, **unseen})
    _WORKER["grasps"] = {}
    _WORKER["drops"] = drops


def _grasps_O(key):
    cache = _WORKER["grasps"]
    if key not in cache:
        cache[key] = grasp_set(key, _WORKER["renderer"].pool[key])
    return cache[key]


# ---- labelling, culled --------------------------------------------------------------------------
# `grasps_in_world` (core.antipodal) tests every finger sample of every candidate grasp against
# every primitive of every object in the scene: ~80 % of a sample's time. The culled version below
# returns the same indices: it tests only the grasps that are still clear (the checks are ANDed)
# and, per object, only those whose finger samples can reach the object's bounding sphere; the
# points it does test are computed by the same expressions, so every decision is the original's.
_CULL_EPS = 1e-6


def _primitive_radius(p) -> float:
    if p.kind == "box":
        return float(np.linalg.norm(p.size)) / 2
    if p.kind == "sphere":
        return float(p.size[0])
    if p.kind == "cylinder":
        return math.hypot(p.size[0], p.size[1] / 2)
    if p.kind == "capsule":
        return float(p.size[0] + p.size[1] / 2)
    if p.kind == "ellipsoid":
        return float(max(p.size))
    raise ValueError(p.kind)


def bounding_radius(model) -> float:
    """Radius about the object frame's origin that contains every primitive (an imported object, which
    has none: its convex hull's vertices, which hold every convex piece of its collision model)."""
    if not model.primitives and getattr(model, "hull_points", None) is not None:
        return float(np.linalg.norm(model.hull_points, axis=1).max())
    return max(float(np.linalg.norm(p.xyz)) + _primitive_radius(p) for p in model.primitives)


def _fingers_free_culled(tcp, a, d, width, inv, table_z) -> np.ndarray:
    g = _finger_grid(4)
    b = np.cross(d, a)
    ok = np.ones(len(tcp), dtype=bool)
    reach_dz = max(PALM_BEHIND_TCP * 0.5, FINGERTIP_BEYOND_TCP)
    for extra in (0.003, 0.012):
        half_open = width / 2 + extra
        reach = half_open + FINGER_THICKNESS + FINGER_WIDTH / 2 + reach_dz  # >= |sample - tcp|
        rows = np.nonzero(ok)[0]
        if len(rows) == 0:
            break
        # the table test needs only z: the same expression, one coordinate (the same floats)
        spread = g[None, :, 0] * (half_open[rows, None] + g[None, :, 1])
        z = tcp[rows, None, 2] + spread * a[rows, None, 2] + g[None, :, 2] * b[rows, None, 2] + g[None, :, 3] * d[rows, None, 2]
        ok[rows[np.any(z < table_z + 0.001, axis=1)]] = False
        near = [(m, Xinv, ok[rows] & (np.linalg.norm(tcp[rows] - centre, axis=1) <= reach[rows] + radius + _CULL_EPS))
                for m, Xinv, centre, radius in inv]
        need = np.zeros(len(rows), dtype=bool)
        for _, _, live in near:
            need |= live
        if not need.any():
            continue
        r2 = rows[need]
        P = (tcp[r2, None, :] + (g[None, :, 0] * (half_open[r2, None] + g[None, :, 1]))[..., None] * a[r2, None, :]
             + g[None, :, 2, None] * b[r2, None, :] + g[None, :, 3, None] * d[r2, None, :])
        pos = np.full(len(rows), -1)
        pos[need] = np.arange(len(r2))
        for m, Xinv, live in near:
            live &= ok[rows]
            if not live.any():
                continue
            flat = P[pos[live]].reshape(-1, 3)
            inside = m.contains(flat @ Xinv[:3, :3].T + Xinv[:3, 3]).reshape(-1, P.shape[1])
            ok[rows[live][inside.any(axis=1)]] = False
    return ok


def _culled_objects(scene):
    return [(m, np.linalg.inv(X), np.asarray(X)[:3, 3], bounding_radius(m)) for m, X in scene]


def grasps_in_world_culled(grasps_W, approach_of, scene, max_axis_tilt_deg: float = 15.0, table_z: float = 0.0):
    """`core.antipodal.grasps_in_world` with the culling above (same arguments, same result)."""
    return grasps_in_world(grasps_W, approach_of, scene, max_axis_tilt_deg, table_z,
                           prepare=_culled_objects, fingers_free=_fingers_free_culled)


def rectangles_for_scene(placed, grasps_of, X_WC, camera, depth, rng, max_per_object=MAX_POSITIVES_PER_OBJECT,
                         approaches=APPROACHES, culled: bool = True, drops=None):
    """Ground-truth rectangles: antipodal grasps executable along one of `approaches` ("ray": the
    camera's viewing ray through the grasp; "down": straight down), projected into the image.
    drops(key, X_WO) -> (N,) bool over grasps_of(key) (niryo.holds.HoldDrops): grasps left out,
    the downward candidates that did not hold in their hold table."""
    unknown = set(approaches) - {"ray", "down"}
    if unknown or not approaches:
        raise ValueError(f"approaches {approaches!r}: use 'ray' and/or 'down'")
    eye = X_WC.translation()
    X_CW = X_WC.inverse()
    R_CW, t_CW = X_CW.rotation().matrix(), X_CW.translation()
    scene = [(p.model, p.X_WO) for p in placed]
    directions = {"ray": lambda c: (c - eye) / np.linalg.norm(c - eye, axis=1, keepdims=True),
                  "down": lambda c: np.tile([0.0, 0.0, -1.0], (len(c), 1))}
    executable = grasps_in_world_culled if culled else grasps_in_world
    rects = []
    for p in placed:
        gW = grasps_of(p.key).transformed(p.X_WO)
        keep = np.unique(np.concatenate([executable(gW, directions[a], scene) for a in approaches])).astype(int)
        if drops is not None:
            keep = keep[~drops(p.key, p.X_WO)[keep]]
        if max_per_object is not None and len(keep) > max_per_object:
            keep = rng.choice(keep, max_per_object, replace=False)
        for i in keep:
            c, a, w = gW.center[i], gW.axis[i], gW.width[i]
            ends = np.stack([c - a * w / 2, c + a * w / 2, c])
            P = ends @ R_CW.T + t_CW
            if np.any(P[:, 2] <= 0.05):
                continue
            uv = camera.project(P)
            if not camera.in_image(uv[2:], margin=2)[0]:
                continue
            u, v = np.round(uv[2]).astype(int)
            d = depth[v, u]
            if d > 0 and np.isfinite(d) and d < P[2, 2] - 0.04:  # something stands in front of it
                continue
            vec = uv[1] - uv[0]
            span = float(np.linalg.norm(vec))
            if span < 2.0:
                continue
            width_px = span * (w + 0.012) / w  # the open jaws sit just outside the contacts
            jaw_px = FINGER_WIDTH * camera.fx / P[2, 2]
            angle = math.atan2(-vec[1], vec[0])
            rects.append(GraspRectangle(float(uv[2, 0]), float(uv[2, 1]), float(((angle + math.pi / 2) % math.pi) - math.pi / 2),
                                        width_px, jaw_px))
    return rects


def negatives_for(rects, camera, center_px, rng, n=None, radius=112):
    """Rectangles far from every positive in position or angle (Cornell's cneg)."""
    out = []
    n = n if n is not None else max(5, min(2 * len(rects), 20))
    for _ in range(n * 20):
        if len(out) >= n:
            break
        x, y = np.asarray(center_px) + rng.uniform(-radius, radius, 2)
        ang = float(rng.uniform(-math.pi / 2, math.pi / 2))
        w = float(rng.uniform(20, 70))
        cand = GraspRectangle(x, y, ang, w, w / 2)
        if all(np.hypot(r.x - x, r.y - y) > 15 or angle_difference(r.angle, ang) > math.radians(45) for r in rects):
            out.append(cand)
    return out


def _sample_camera(rng, ws_center):
    target = np.array([*ws_center, 0.0]) + np.array([*rng.uniform(-0.02, 0.02, 2), 0.0])
    tilt = math.radians(rng.uniform(0.0, 40.0))
    az = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(0.32, 0.45)
    eye = target + dist * np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
    return look_at(eye, target, float(rng.uniform(-math.pi, math.pi))), math.degrees(tilt)


def sample_path(out: Path, i: int, suffix: str) -> Path:
    return out / f"{i // 100 + 1:02d}" / f"pcd{i:04d}{suffix}"


def _scene(r, seed: int, i: int, unseen_fraction: float):
    """Scene i of a dataset: (rng, unseen, placed objects, X_WC, tilt), drawn before rendering."""
    sc = r.scenario
    rng = np.random.default_rng([seed, i])
    unseen = rng.random() < unseen_fraction
    keys = _WORKER["unseen"] if unseen else _WORKER["seen"]
    # within +-5 cm of the workspace centre: what a 224 px crop sees at these distances
    placed = place_objects(rng, keys, int(rng.integers(1, 4)), r.pool, sc.workspace.center, PLACEMENT_HALF)
    X_WC, tilt = _sample_camera(rng, sc.workspace.center)
    return rng, unseen, placed, X_WC, tilt


def _generate_one(args):
    """Scene i rendered and labelled: its files written under `out`, or (out None: a Ray worker,
    whose node may not see the driver's folder) returned as {relative path: bytes} for the driver
    to write. Returns (i, positives, files or None)."""
    out, i, seed, unseen_fraction = args
    r = _WORKER["renderer"]
    sc = r.scenario
    rng, unseen, placed, X_WC, tilt = _scene(r, seed, i, unseen_fraction)
    rgb, depth = r.render(placed, X_WC, rng, noise=True)
    rects = rectangles_for_scene(placed, _grasps_O, X_WC, r.camera, depth, rng, drops=_WORKER.get("drops"))
    centre_px = r.camera.project(X_WC.inverse() @ np.array([*sc.workspace.center, 0.0]))
    neg = negatives_for(rects, r.camera, centre_px, rng)
    meta = {
        "camera": r.camera.as_dict(),
        "X_WC": X_WC.GetAsMatrix4().tolist(),
        "workspace_center_px": [float(v) for v in centre_px],
        "objects": [p.key for p in placed],
        "split": "unseen" if unseen else "seen",
        "tilt_deg": tilt,
    }
    files = {  # the encoders' bytes are cv2.imwrite's; camera.json last: it marks the sample complete
        "r.png": cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes(),
        "d.tiff": cv2.imencode(".tiff", depth.astype(np.float32))[1].tobytes(),
        "cpos.txt": cornell_text(rects).encode(),
        "cneg.txt": cornell_text(neg).encode(),
        "camera.json": json.dumps(meta).encode(),
    }
    files = {str(sample_path(Path(), i, k)): v for k, v in files.items()}
    if out is None:
        return i, len(rects), files
    write_files(out, files)
    return i, len(rects), None


def _map_scenes(fn, init, jobs, workers: int, chunksize: int, executor: str = "local", address=None, initargs=()):
    """Results of fn over jobs (unordered): in this process, a local pool of `workers` initialised by
    `init`, or Ray (core.executor.map_jobs)."""
    return map_jobs(fn, jobs, workers, init, initargs, executor=executor, address=address, chunksize=chunksize)


class DatasetError(DrakeGraspError, ValueError):
    """A dataset folder or file that cannot be used (the message names it)."""


def dataset_info(out_dir) -> dict | None:
    """The folder's dataset.json (generator, seed, unseen_fraction, scenes), or None when it has none
    (folders written before it existed, or a real Cornell copy)."""
    path = Path(out_dir) / "dataset.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: not valid JSON ({e})") from e


def data_command(out_dir) -> str | None:
    """The command that writes this folder again, from its dataset.json."""
    info = dataset_info(out_dir)
    if not info:
        return None
    missing = [k for k in ("scenes", "seed") if k not in info]
    if missing:
        raise DatasetError(f"{Path(out_dir) / 'dataset.json'}: no {' or '.join(missing)} field (the file was not "
                           "written by `drake-grasp dataset grconvnet`; delete it or write the folder again)")
    command = f"drake-grasp dataset grconvnet --out {out_dir} --scenes {info['scenes']} --seed {info['seed']}"
    if info.get("objects"):  # a dataset of given objects (their content hashes are in dataset.json)
        command += " --objects " + " ".join(info["objects"])
    if info.get("holds"):  # labels from the grasps that held (the tables' SHA-256 is in dataset.json)
        command += f" --holds {info['holds']['dir']}"
    return command


def _record_dataset(out: Path, scenes: int, seed: int, unseen_fraction: float, objects=(), holds=None) -> None:
    """Writes dataset.json; refuses to resume a folder begun with another seed, unseen fraction,
    objects or hold tables (the scenes would mix two datasets and `relabel` could not replay them)."""
    from drake_grasp.core.library import object_hashes

    info = dataset_info(out)
    record = {"generator": "drake-grasp dataset grconvnet", "seed": seed, "unseen_fraction": unseen_fraction}
    if objects:  # only when set: a default dataset's record is as before
        record.update(objects=list(objects), object_sha256=object_hashes(objects))
    if holds:
        record["holds"] = holds
    if info is not None:
        for field_ in ("seed", "unseen_fraction", "objects", "object_sha256", "holds"):
            if info.get(field_) != record.get(field_):
                raise DatasetError(f"{out / 'dataset.json'}: this folder was begun with {field_} = "
                                   f"{info.get(field_)!r}, not {record.get(field_)!r}; resume it with the same "
                                   "value or use another --out")
        scenes = max(scenes, int(info.get("scenes", 0)))
    (out / "dataset.json").write_text(json.dumps({**record, "scenes": scenes}))


def generate(out_dir, scenes: int, seed: int = 0, workers: int = 2, unseen_fraction: float = 0.15,
             progress: bool = True, objects=(), executor: str = "local", address: str | None = None,
             holds_dir=None, hold_check: tuple | None = None) -> dict:
    """Writes `scenes` samples; resumable (existing complete samples are kept; a folder begun with
    another seed is refused with DatasetError). `objects`: the scenes' objects (catalogue names or
    library entries; default the catalogue and procedural shapes), with no unseen split. executor
    "ray": the scenes are rendered by Ray tasks and their files written here by this process (the
    nodes need not share a filesystem); the folder is the one a local run writes. holds_dir: hold
    tables (`holds build grconvnet`): a downward candidate that did not hold is no rectangle
    (niryo.holds.HoldDrops; every table the pool needs must be there, checked first: DatasetError;
    hold_check: what hold_tables returned for these holds_dir and objects, when the caller has
    already checked). Returns a summary."""
    objects = tuple(objects or ())
    if objects:
        unseen_fraction = 0.0
    out = Path(out_dir)
    holds, drops = hold_check if holds_dir and hold_check else hold_tables(holds_dir, objects, workers, progress)
    out.mkdir(parents=True, exist_ok=True)  # after the checks: a refused call creates nothing
    _record_dataset(out, scenes, seed, unseen_fraction, objects, holds)
    hashes = json.loads((out / "dataset.json").read_text()).get("object_sha256") or {}
    todo = [i for i in range(scenes) if not sample_path(out, i, "camera.json").exists()]
    t0 = time.perf_counter()
    positives = []
    sink = None if executor == "ray" else str(out)
    jobs = [(sink, i, seed, unseen_fraction) for i in todo]
    def kept():  # Ctrl-C or SIGTERM: the workers are stopped; every finished scene stays
        done = sum(1 for i in range(scenes) if sample_path(out, i, "camera.json").exists())
        return (f"interrupted: {done} of {scenes} scenes are in {out}; rerun the same command to finish "
                "(the finished ones are kept)")

    results = _map_scenes(_generate_one, _worker_init, jobs, workers, 4, executor, address, (objects, hashes, drops))
    for k, (_, npos, files) in enumerate(interruptible(results, kept), 1):
        if files:
            write_files(out, files)
        positives.append(npos)
        if progress and (k % 10 == 0 or k == len(jobs)):
            rate = k / (time.perf_counter() - t0)
            sys.stderr.write(f"\rdataset: {k}/{len(jobs)} scenes, {rate:.1f}/s, eta {(len(jobs) - k) / rate:.0f} s   ")
            sys.stderr.flush()
    if progress and jobs:
        sys.stderr.write("\n")
    wall = time.perf_counter() - t0
    return {"out": str(out), "scenes": scenes, "written": len(jobs), "wall_s": wall,
            "scenes_per_s": len(jobs) / wall if wall > 0 else None,
            "mean_positives": float(np.mean(positives)) if positives else None,
            "empty_scenes": int(sum(1 for p in positives if p == 0)), "executor": executor}


class RelabelError(DrakeGraspError, ValueError):
    pass


def hold_tables(holds_dir, objects=(), workers: int = 1, progress: bool = False) -> tuple[dict | None, object]:
    """(dataset.json's record of the tables, niryo.holds.HoldDrops), or (None, None) without
    holds_dir; DatasetError naming what is missing. `workers` share out finding the tables' grasps
    (minutes for the whole pool on one core) on this machine, at most one a core (a Ray run's
    --workers count the cluster's); `progress` shows it on stderr."""
    if not holds_dir:
        return None, None
    import os

    workers = max(1, min(int(workers), os.cpu_count() or 1))
    from drake_grasp.niryo.holds import check_tables

    def shown(done, total):
        sys.stderr.write(f"\rdataset: reading hold tables, {done}/{total} objects" + ("\n" if done == total else "   "))
        sys.stderr.flush()

    seen, unseen = object_pools(SCALES, objects)
    try:
        return check_tables(holds_dir, {**seen, **unseen}, objects=objects, workers=workers,
                            progress=shown if progress else None)
    except ValueError as e:
        raise DatasetError(str(e)) from None


def _relabel_init(objects=(), drops=None):
    import types

    seen, unseen = object_pools(SCALES, objects)
    _WORKER["seen"], _WORKER["unseen"] = list(seen), list(unseen)
    _WORKER["renderer"] = types.SimpleNamespace(pool={**seen, **unseen}, scenario=Scenario())
    _WORKER["grasps"] = {}
    _WORKER["drops"] = drops


def _relabel_one(args):
    out, i, seed, unseen_fraction, max_per_object = args
    out = Path(out)
    cam_path = sample_path(out, i, "camera.json")
    meta = json.loads(cam_path.read_text())
    _rng, _unseen, placed, X_WC, _tilt = _scene(_WORKER["renderer"], seed, i, unseen_fraction)
    if [p.key for p in placed] != meta.get("objects") or not np.allclose(X_WC.GetAsMatrix4(), meta.get("X_WC"), atol=1e-9):
        raise RelabelError(f"{cam_path}: the scene replayed with seed {seed} is not the one saved (objects "
                           f"{[p.key for p in placed]} vs {meta.get('objects')}); wrong --seed, or the dataset was "
                           "written by another version of the generator")
    depth = cv2.imread(str(sample_path(out, i, "d.tiff")), cv2.IMREAD_UNCHANGED)
    if depth is None:
        raise RelabelError(f"{sample_path(out, i, 'd.tiff')}: not a readable depth TIFF")
    camera = CameraModel(**meta["camera"])
    rng = np.random.default_rng([seed, i, 1])
    rects = rectangles_for_scene(placed, _grasps_O, X_WC, camera, depth, rng, max_per_object, drops=_WORKER.get("drops"))
    write_cornell(sample_path(out, i, "cpos.txt"), rects)
    write_cornell(sample_path(out, i, "cneg.txt"), negatives_for(rects, camera, meta["workspace_center_px"], rng))
    return i, len(rects)


def relabel(out_dir, seed: int = 0, workers: int = 2, unseen_fraction: float = 0.15,
            max_per_object=MAX_POSITIVES_PER_OBJECT, progress: bool = True, holds_dir=None) -> dict:
    """Rewrites the ground-truth rectangles (cpos/cneg) of a dataset this generator wrote, from its
    saved depth images and the scenes replayed from `seed` (no rendering). Raises RelabelError when a
    replayed scene differs from the saved one (objects or camera pose). holds_dir: from the grasps
    that held, as generate's (checked first); without it, from every executable grasp (a
    hold-checked folder is relabelled back). dataset.json records which, once every scene is done."""
    out = Path(out_dir)
    idx = sorted(int(p.name[3:-11]) for p in out.rglob("pcd*camera.json"))
    if not idx:
        raise RelabelError(f"{out}: no pcdNNNNcamera.json files (only datasets written by `drake-grasp dataset "
                           "grconvnet` can be relabelled)")
    info = dataset_info(out) or {}
    objects = tuple(info.get("objects") or ())
    if objects:  # a dataset of given objects has no unseen split
        unseen_fraction = info.get("unseen_fraction", 0.0)
    if holds_dir and not info:
        raise RelabelError(f"{out}: no dataset.json, so the folder could not record its hold tables; write it again "
                           "with `drake-grasp dataset grconvnet --holds`")
    try:
        holds, drops = hold_tables(holds_dir, objects, workers, progress)
    except DatasetError as e:
        raise RelabelError(str(e)) from None
    jobs = [(str(out), i, seed, unseen_fraction, max_per_object) for i in idx]
    t0 = time.perf_counter()
    counts = []
    for k, (_, n) in enumerate(_map_scenes(_relabel_one, _relabel_init, jobs, workers, 8, initargs=(objects, drops)), 1):
        counts.append(n)
        if progress and (k % 50 == 0 or k == len(jobs)):
            sys.stderr.write(f"\rrelabel: {k}/{len(jobs)} scenes, {k / (time.perf_counter() - t0):.1f}/s   ")
            sys.stderr.flush()
    if progress:
        sys.stderr.write("\n")
    if info:  # the labels are now what generating the folder with (or without) these tables writes
        info.pop("holds", None)
        if holds:
            info["holds"] = holds
        (out / "dataset.json").write_text(json.dumps(info))
    return {"out": str(out), "relabelled": len(counts), "wall_s": time.perf_counter() - t0,
            "mean_positives": float(np.mean(counts)), "empty_scenes": int(sum(1 for n in counts if n == 0))}


# ---- loading ---------------------------------------------------------------------------------
@dataclass
class CornellSample:
    rgb_path: Path
    depth_path: Path
    pos_path: Path
    meta: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.rgb_path.name[:-5]

    def load(self, depth_scale: float = 1.0):
        """(rgb uint8 RGB, depth float32 metres, positive rectangles)."""
        bgr = cv2.imread(str(self.rgb_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DatasetError(f"{self.rgb_path}: not a readable image")
        depth = cv2.imread(str(self.depth_path), cv2.IMREAD_UNCHANGED)
        if depth is None:
            raise DatasetError(f"{self.depth_path}: not a readable depth TIFF")
        if depth.shape[:2] != bgr.shape[:2]:
            raise DatasetError(f"{self.depth_path}: {depth.shape[1]}x{depth.shape[0]} depth beside a "
                               f"{bgr.shape[1]}x{bgr.shape[0]} image")
        try:
            rects = read_cornell(self.pos_path)
        except (ValueError, UnicodeDecodeError) as e:
            raise DatasetError(str(e)) from None
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth.astype(np.float32) * depth_scale, rects

    def center_px(self, shape) -> tuple[float, float]:
        """The crop centre: the workspace centre when known (our data), else the image centre."""
        if "workspace_center_px" in self.meta:
            return tuple(self.meta["workspace_center_px"])
        return (shape[1] / 2.0, shape[0] / 2.0)

    def object_key(self):
        return self.meta.get("objects")


def find_samples(root) -> list[CornellSample]:
    """Every pcdNNNNr.png under root with its d.tiff and cpos.txt (and camera.json if present).
    Works on the project's data and on a user's own copy of the Cornell dataset."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset folder")
    samples = []
    for rgb in sorted(root.rglob("pcd*r.png")):
        stem = rgb.name[:-5]
        d, pos, cam = rgb.with_name(stem + "d.tiff"), rgb.with_name(stem + "cpos.txt"), rgb.with_name(stem + "camera.json")
        for need in (d, pos):
            if not need.exists():
                raise DatasetError(f"{need}: missing (every pcdNNNNr.png needs its pcdNNNNd.tiff and pcdNNNNcpos.txt); "
                                   "a sample left out would change the scores silently")
        try:
            meta = json.loads(cam.read_text()) if cam.exists() else {}
        except (ValueError, UnicodeDecodeError) as e:
            raise DatasetError(f"{cam}: not valid JSON ({e})") from None
        if not isinstance(meta, dict):
            raise DatasetError(f"{cam}: expected a JSON object, got {type(meta).__name__}")
        samples.append(CornellSample(rgb, d, pos, meta))
    if not samples:
        raise DatasetError(f"{root}: no Cornell-format samples (pcdNNNNr.png + pcdNNNNd.tiff + pcdNNNNcpos.txt)")
    return samples


def image_wise_split(samples, test_fraction: float = 0.1, seed: int = 0):
    """Shuffled images (Cornell's image-wise split); on our data only 'seen'-shape scenes."""
    pool = [s for s in samples if s.meta.get("split", "seen") == "seen"]
    idx = np.random.default_rng(seed).permutation(len(pool))
    n_test = max(1, int(round(len(pool) * test_fraction)))
    return [pool[i] for i in idx[n_test:]], [pool[i] for i in idx[:n_test]]


def object_wise_split(samples):
    """(train, test) with test = scenes of shapes never seen in training.

    Our data carries the split in camera.json. A real Cornell copy has no object labels here:
    this raises ValueError saying so (use the image-wise split there)."""
    if not all("split" in s.meta for s in samples):
        raise ValueError("object-wise split needs per-sample object labels (camera.json 'split'); "
                         "this dataset has none — use the image-wise split")
    return [s for s in samples if s.meta["split"] == "seen"], [s for s in samples if s.meta["split"] == "unseen"]
