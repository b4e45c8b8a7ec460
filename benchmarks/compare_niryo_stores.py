"""Two Niryo stores' runs of one campaign, trial for trial: outcomes and grasp heights.

    python benchmarks/compare_niryo_stores.py BEFORE.sqlite AFTER.sqlite [--campaign niryo] [--show PREFIX]

e.g. the store at an earlier commit against today's:

    git show c0e7e09:results/niryo/results.sqlite > /tmp/before.sqlite
    python benchmarks/compare_niryo_stores.py /tmp/before.sqlite results/niryo/results.sqlite

Prints each trial whose outcome (success, completed, failure) differs, how many trials' grasps
went more than 1 mm lower or higher, per object, and the range of the change. --show PREFIX (e.g.
bottle/0/): every trial whose key starts with it, with its grasp's TCP height (and x, y) before and after.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

from drake_grasp.core.store import ResultsStore


def records(path, campaign: str) -> dict:
    store = ResultsStore(path, readonly=True)
    try:
        return {r["key"]: r for r in store.records(campaign)}
    finally:
        store.close()


def _z(r) -> str:
    """The grasp's TCP position, its height first (cm)."""
    if not r.get("grasp_xyz"):
        return "-"
    x, y, z = (v * 100 for v in r["grasp_xyz"])
    return f"{z:.2f} cm (x {x:.1f}, y {y:.1f})"


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--campaign", default="niryo")
    p.add_argument("--show", metavar="PREFIX", help="list the trials whose key starts with PREFIX")
    a = p.parse_args(argv)
    old, new = records(a.before, a.campaign), records(a.after, a.campaign)
    common = sorted(set(old) & set(new))
    changed, moved = [], {"lower": defaultdict(list), "higher": defaultdict(list)}
    for k in common:
        o, n = old[k], new[k]
        if (o["success"], o["completed"], o["failure"]) != (n["success"], n["completed"], n["failure"]):
            changed.append(k)
            print(f"{k}: {o['failure'] or 'ok'} -> {n['failure'] or 'ok'}")
        if o.get("grasp_xyz") and n.get("grasp_xyz"):
            dz = (n["grasp_xyz"][2] - o["grasp_xyz"][2]) * 1000
            if abs(dz) > 1.0:
                moved["lower" if dz < 0 else "higher"][k.split("/")[0]].append(abs(dz))
        if a.show and k.startswith(a.show):
            print(f"  {k}: {_z(o)} {o['failure'] or 'ok'} -> {_z(n)} {n['failure'] or 'ok'}")
    print(f"{len(common)} trials in both ({len(old)} before, {len(new)} after); outcome changed: {len(changed)}")
    for way, per in moved.items():
        for obj, v in sorted(per.items()):
            print(f"  {len(v)} {obj} grasps {way} by {min(v):.1f}-{max(v):.1f} mm")
    return {"common": len(common), "changed": changed,
            "moved": {w: {o: len(v) for o, v in per.items()} for w, per in moved.items()}}


if __name__ == "__main__":
    main()
