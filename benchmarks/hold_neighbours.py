"""Do nearby grasps hold alike? If they do, a hold table could test one grasp of each small cluster
and give its label to the rest: this measures, on the visuomotor tables already built, how often
that label would be wrong, and counts how many grasps GR-ConvNet's tables would then need to test.

For each built executed-height table (400 surface samples an object), the candidates are clustered
as a sharing table's build groups them (core.holds.share_groups, greedy in a seeded order): a grasp
not yet in a cluster starts one, and takes every unclustered grasp whose closing point is within R
of its own and whose closing axis is within A of its own (sign ignored). Each member gets its
representative's label; "error" is the share of members (the representatives excluded) whose own
label differs. The same clustering is then counted on GR-ConvNet's grasp sets (3,000 surface
samples, as niryo.holds tests them). Reads tables only; no physics. The visuomotor part took 78 s
on one core (2026-12-22, --skip-grconvnet). The GR-ConvNet count has not been run to the end here:
working out where the pick closes on its grasps took about 20 minutes of one core (12 min of wall
clock under load since the ray pruning of 2026-12-23, studies/hold_truth.md). At 2 mm / 5°
`holds build grconvnet` prints it: 19,779 executions for 333,643 grasps (2026-12-23).

    python benchmarks/hold_neighbours.py --holds results/holds                   # writes benchmarks/hold_neighbours.json
    python benchmarks/hold_neighbours.py --holds results/holds --skip-grconvnet  # the committed JSON
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from drake_grasp.core.holds import MissingHoldTable, candidates, hold_mask, share_groups
from drake_grasp.core.scene import CATALOGUE_SCALES, object_pools
from drake_grasp.visuomotor.holdtruth import hold_table_items

RADII_M = (0.002, 0.004, 0.006)
ANGLES_DEG = (5.0, 10.0, 15.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--holds", default="results/holds", help="a folder of visuomotor executed-height hold tables")
    ap.add_argument("--out", default="benchmarks/hold_neighbours.json")
    ap.add_argument("--skip-grconvnet", action="store_true", help="only the visuomotor tables' errors")
    args = ap.parse_args(argv)
    seen, unseen = object_pools(CATALOGUE_SCALES)
    pool = {**seen, **unseen}
    tables = []
    for _, model, g, d in hold_table_items(pool, height="executed"):
        idx = candidates(g, d)
        try:
            held = hold_mask(model, g, d, args.holds)[idx]
        except MissingHoldTable:
            continue
        if len(idx):
            tables.append((g.center[idx], g.axis[idx], held))
    n_grasps = sum(len(held) for _, _, held in tables)
    print(f"{len(tables)} visuomotor tables found in {args.holds}, {n_grasps} grasps, "
          f"{100 * np.mean(np.concatenate([held for _, _, held in tables])):.1f} % held")
    rows = []
    for r in RADII_M:
        for a in ANGLES_DEG:
            reps = members = wrong = 0
            for c, ax, held in tables:
                rep = share_groups(c, ax, r, a)
                m = rep != np.arange(len(rep))
                reps += int((~m).sum())
                members += int(m.sum())
                wrong += int((held[m] != held[rep[m]]).sum())
            rows.append({"radius_m": r, "angle_deg": a, "visuomotor_tested": reps, "visuomotor_grasps": n_grasps,
                         "members": members, "wrong": wrong,
                         "error_of_all": wrong / n_grasps if n_grasps else float("nan")})
            print(f"R {1000 * r:.0f} mm, A {a:.0f} deg: visuomotor tests {reps} of {n_grasps} "
                  f"({n_grasps / max(reps, 1):.2f}x fewer), {wrong} of {members} members labelled wrong "
                  f"({100 * wrong / n_grasps:.2f} % of all grasps)", flush=True)
    if not args.skip_grconvnet:
        from drake_grasp.niryo.holds import hold_table_items as grconvnet_items

        items = grconvnet_items(pool)
        sets = []
        for _, _, g, d in items:
            idx = candidates(g, d)
            sets.append((g.center[idx], g.axis[idx]))
        total = sum(len(c) for c, _ in sets)
        for row in rows:
            row["grconvnet_grasps"] = total
            row["grconvnet_tested"] = sum(int((share_groups(c, ax, row["radius_m"], row["angle_deg"])
                                               == np.arange(len(c))).sum()) for c, ax in sets)
            print(f"R {1000 * row['radius_m']:.0f} mm, A {row['angle_deg']:.0f} deg: GR-ConvNet tests "
                  f"{row['grconvnet_tested']} of {total} ({total / max(row['grconvnet_tested'], 1):.1f}x fewer)",
                  flush=True)
    Path(args.out).write_text(json.dumps({"holds": args.holds, "tables": len(tables), "rows": rows}, indent=2))
    print(args.out)


if __name__ == "__main__":
    main()
