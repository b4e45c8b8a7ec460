"""How often is a shared hold label wrong on GR-ConvNet's own grasp sets? (issue 33, point 4)

GR-ConvNet's hold tables run one grasp of each 2 mm / 5 degree group and give its label to the
others (niryo.holds.grconvnet_test, core.holds.share_groups). benchmarks/hold_neighbours.py
measured the error of that on the visuomotor tables, where every grasp ran. This runs, for the
built GR-ConvNet tables of the given objects, a seeded sample of the grasps that did not run,
each in the same physics test without sharing, and counts how often its own verdict differs from
the label it was given: the shared labels' error on these sets, with a 95 % Wilson interval.

    python benchmarks/hold_share_audit.py --holds results/holds --objects cube@1 banana@1 --per-table 40
    # writes benchmarks/hold_share_audit.json

One worker per --workers; a grasp costs 0.6-1.1 s of one core. A table not yet built is skipped
and named.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from drake_grasp.core.holds import HoldTest, candidates, hold_labels, table_path
from drake_grasp.core.scene import pool_entries
from drake_grasp.core.stats import wilson
from drake_grasp.niryo.holds import grconvnet_test, hold_table_items


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--holds", default="results/holds", help="the folder with GR-ConvNet's (shared) tables")
    ap.add_argument("--objects", nargs="+", required=True, metavar="KEY", help="pool keys, e.g. cube@1 box_00")
    ap.add_argument("--per-table", type=int, default=40, help="grasps that did not run, sampled per table")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/hold_share_audit.json")
    args = ap.parse_args(argv)
    try:
        chosen = pool_entries(args.objects)
    except ValueError as e:
        print(f"error: --objects: {e}")
        return 2
    shared, own = grconvnet_test(), HoldTest()
    rng = np.random.default_rng(args.seed)
    rows, skipped, t0 = [], [], time.perf_counter()
    for key, model, g, d in hold_table_items(chosen):
        idx = candidates(g, d)
        path = table_path(args.holds, model, g, d, shared)
        if not len(idx):
            continue
        if not path.exists():
            skipped.append(key)
            continue
        with np.load(path) as z:
            given, tested = z["held"], z["tested"]
        members = np.flatnonzero(~tested)
        pick = np.sort(rng.choice(members, size=min(args.per_table, len(members)), replace=False))
        if not len(pick):
            continue
        sel = idx[pick]
        r = hold_labels(model, g.center[sel], g.axis[sel], d, g.width[sel], test=own, workers=args.workers)
        wrong = int((r["held"] != given[pick]).sum())
        rows.append({"key": key, "approach_O": [float(x) for x in d], "candidates": int(len(idx)),
                     "tested": int(tested.sum()), "audited": int(len(pick)), "wrong": wrong,
                     "held_given": int(given[pick].sum()), "held_own": int(r["held"].sum())})
        print(f"{key} {[round(float(x), 3) for x in d]}: {wrong} of {len(pick)} shared labels differ from the grasp's own "
              f"({int(tested.sum())} of {len(idx)} ran)", flush=True)
    n, w = sum(r["audited"] for r in rows), sum(r["wrong"] for r in rows)
    lo, hi = wilson(w, n) if n else (float("nan"), float("nan"))
    summary = {"holds": args.holds, "objects": args.objects, "per_table": args.per_table, "seed": args.seed,
               "workers": args.workers, "share_radius_m": shared.share_radius_m, "share_angle_deg": shared.share_angle_deg,
               "audited": n, "wrong": w, "error": w / n if n else None, "error_ci95": [lo, hi],
               "skipped_unbuilt": skipped, "wall_s": time.perf_counter() - t0, "tables": rows}
    Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    print(f"{w} of {n} shared labels wrong ({100 * w / max(n, 1):.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]); "
          f"not built, skipped: {' '.join(skipped) or 'none'}; {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
