"""core.antipodal.sample_antipodal, the ground truth of both systems, timed two ways in one run on
the same objects and seeds: the per-ray loop it had before 2026-12-24 (the baseline, kept here)
and the batched test of each ray's exit hits (core.antipodal._exit_faces). Both must give the same
grasps bit for bit: the visuomotor cost, the datasets' labels and the hold tables' file names
depend on them. Reported as the ratio of the two times.

    python benchmarks/antipodal_speed.py                 # every pool object, 3,000 samples (GR-ConvNet's sets)
    python benchmarks/antipodal_speed.py --samples 400   # the visuomotor cost's sets
    python benchmarks/antipodal_speed.py --objects drill@1 arc_00 --out /tmp/a.json
    # writes benchmarks/antipodal_speed.json (or --out)
"""

from __future__ import annotations

import argparse
import json
import time
import zlib
from pathlib import Path
from unittest import mock

import numpy as np

from drake_grasp.core import antipodal
from drake_grasp.core.scene import CATALOGUE_SCALES, object_pools, pool_entries


def _per_ray(model, pts, dirs, t, order, prim, tries: int = 4) -> np.ndarray:
    """The baseline: one ray at a time, each hit tested alone (the loop sample_antipodal had)."""
    out = np.full(len(pts), -1)
    for i in range(len(pts)):
        for j in order[i, :tries]:
            if not np.isfinite(t[i, j]):
                break
            p2 = pts[i] + dirs[i] * t[i, j]
            if antipodal._inside_others(model, p2[None], np.array([prim[j]]))[0]:
                continue
            out[i] = j
            break
    return out


def _timed(model, n, seed, exit_faces):
    with mock.patch.object(antipodal, "_exit_faces", exit_faces):
        t0 = time.perf_counter()
        g = antipodal.sample_antipodal(model, n, np.random.default_rng(seed))
        return g, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", metavar="KEY", help="pool keys (default: the whole pool, seen and unseen)")
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--out", default="benchmarks/antipodal_speed.json")
    args = ap.parse_args(argv)
    if args.objects:
        try:
            chosen = pool_entries(args.objects)
        except ValueError as e:
            print(f"error: --objects: {e}")
            return 2
    else:
        seen, unseen = object_pools(CATALOGUE_SCALES)
        chosen = {**seen, **unseen}
    rows, t_base, t_new = [], 0.0, 0.0
    for key, model in chosen.items():
        seed = zlib.crc32(key.encode())  # as niryo.holds.grasp_set
        base, tb = _timed(model, args.samples, seed, _per_ray)
        new, tn = _timed(model, args.samples, seed, antipodal._exit_faces)
        same = all(np.array_equal(getattr(base, f), getattr(new, f)) for f in ("center", "axis", "width"))
        rows.append({"object": key, "grasps": len(new), "baseline_s": round(tb, 3), "batched_s": round(tn, 3),
                     "ratio": round(tn / tb, 3), "same": same})
        t_base, t_new = t_base + tb, t_new + tn
        print(f"{key}: {len(new)} grasps, {tb:.2f} s -> {tn:.2f} s ({tn / tb:.2f}x), same: {same}", flush=True)
    result = {"samples": args.samples, "objects": len(rows), "baseline_s": round(t_base, 1), "batched_s": round(t_new, 1),
              "ratio": round(t_new / t_base, 3), "all_same": all(r["same"] for r in rows), "rows": rows}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"{len(rows)} objects: {t_base:.1f} s -> {t_new:.1f} s ({t_new / t_base:.2f}x), "
          f"every set the same: {result['all_same']}; {args.out}")
    return 0 if result["all_same"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
