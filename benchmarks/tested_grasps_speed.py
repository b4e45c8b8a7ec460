"""Where does the pick close on a grasp set? core.holds.executed_grasps casts straight-down rays
on the object's mesh to find its top under each grasp's jaws. This times it two ways in one run,
on the same grasp sets: every ray against every triangle (the baseline, what it did before
2026-12-23), and each grasp's rays against only the triangles whose (x, y) box they can meet
(core.holds._down_hits), and checks that both give the same grasps bit for bit (the hold tables'
file names hash them). Reported as the ratio of the two times, per object.

    python benchmarks/tested_grasps_speed.py                      # GR-ConvNet's sets (3,000 samples)
    python benchmarks/tested_grasps_speed.py --objects banana@1 arc_00 --out /tmp/speed.json
    # writes benchmarks/tested_grasps_speed.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from unittest import mock

import numpy as np

from drake_grasp.core import holds
from drake_grasp.core.antipodal import _ray_hits
from drake_grasp.core.scene import pool_entries


def _every_triangle(origins, tri, lo_xy, hi_xy, margin=0.0):
    return _ray_hits(origins, np.tile(holds.DOWN, (len(origins), 1)), tri).min(axis=1)


def _executed(key, model, d, down_hits):
    from drake_grasp.niryo import holds as nh

    nh._TESTED.clear()
    with mock.patch.object(holds, "_down_hits", down_hits):
        t0 = time.perf_counter()
        g = nh.tested_grasps(key, model, d)
        return g, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=["cube@1", "banana@1", "drill@1", "arc_00"], metavar="KEY")
    ap.add_argument("--out", default="benchmarks/tested_grasps_speed.json")
    args = ap.parse_args(argv)
    from drake_grasp.core.antipodal import object_mesh
    from drake_grasp.niryo.holds import grasp_set

    try:
        chosen = pool_entries(args.objects)
    except ValueError as e:
        print(f"error: --objects: {e}")
        return 2
    rows = []
    for key, model, d in holds.pool_approaches(chosen):
        grasp_set(key, model)  # sampled once, outside both timings
        base, t_base = _executed(key, model, d, _every_triangle)
        new, t_new = _executed(key, model, d, holds._down_hits)
        same = all(np.array_equal(getattr(base, f), getattr(new, f)) for f in ("center", "axis", "width"))
        rows.append({"key": key, "approach_O": [float(x) for x in d], "triangles": int(len(object_mesh(model)[1])),
                     "grasps": int(len(new.center)), "every_triangle_s": t_base, "pruned_s": t_new,
                     "ratio": t_base / max(t_new, 1e-9), "bitwise_equal": bool(same)})
        print(f"{key} {list(d)}: {rows[-1]['triangles']} triangles, {rows[-1]['grasps']} grasps: "
              f"{t_base:.2f} s -> {t_new:.2f} s ({rows[-1]['ratio']:.1f}x), equal: {same}", flush=True)
    tb, tn = sum(r["every_triangle_s"] for r in rows), sum(r["pruned_s"] for r in rows)
    ok = all(r["bitwise_equal"] for r in rows)
    Path(args.out).write_text(json.dumps({"objects": args.objects, "every_triangle_s": tb, "pruned_s": tn,
                                          "ratio": tb / max(tn, 1e-9), "all_equal": ok, "rows": rows}, indent=1) + "\n")
    print(f"all: {tb:.1f} s -> {tn:.1f} s ({tb / max(tn, 1e-9):.1f}x), every set equal: {ok}; {args.out}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
