"""The Niryo trial's perception path (6-DOF pose generation minus inference) and wall time, this
tree against an earlier commit's, in one run:

    python benchmarks/niryo_pose_path.py --baseline 9a30a5a [--reps 4]

make bench's trial figures (perf_suite.py) load the baseline's *trial module* over today's library,
so a change inside the library's perception helpers (detector, calibration, camera) speeds up both
sides there. This script runs the whole baseline tree instead (`git archive` into a temporary
folder, models/ linked to this tree's), in a persistent worker process per tree, the golden
trials' specs A B A B ..., and checks that the records agree (all fields but the wall times).
Only a baseline with the same pipeline gives identical records (9a30a5a: the commit before the
perception windows). Writes benchmarks/niryo_pose_path.json and prints the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from visuomotor_bench import baseline_tree, git, stats, Worker  # noqa: E402

TIMES = ("wall_time_s", "pose_generation_ms", "inference_ms", "ik_ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="9a30a5a", help="the commit to compare with (default: %(default)s)")
    ap.add_argument("--reps", type=int, default=4, help="rounds over the golden specs")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "niryo_pose_path.json"))
    a = ap.parse_args(argv)
    try:
        tree = baseline_tree(a.baseline)
    except Exception as e:  # noqa: BLE001 - an unknown commit is the user's input
        print(f"niryo_pose_path: --baseline {a.baseline}: {e}", file=sys.stderr)
        return 2
    golden = json.loads((ROOT / "tests" / "golden" / "golden_trials.json").read_text())["niryo"]
    specs = [c["spec"] for c in golden if c["spec"]["object"] != "drill"][:2]  # two full picks
    old, new = Worker("baseline", tree, "niryo_pose_path_worker.py"), Worker("new", ROOT, "niryo_pose_path_worker.py")
    rows = {"old": [], "new": []}
    try:
        for spec in specs:  # warm both (imports, caches, the first trial's set-up)
            old(spec=spec), new(spec=spec)
        for _ in range(a.reps):
            for spec in specs:
                rows["old"].append(old(spec=spec))
                rows["new"].append(new(spec=spec))
    finally:
        old.close(), new.close()
    same = all({k: v for k, v in o.items() if k not in TIMES} == {k: v for k, v in n.items() if k not in TIMES}
               for o, n in zip(rows["old"], rows["new"]))
    res = {"date": time.strftime("%Y-%m-%d %H:%M"), "baseline": git("rev-parse", "--short", a.baseline),
           "new": git("rev-parse", "--short", "HEAD"), "specs": [s for s in specs], "reps": a.reps,
           "records_identical": same}
    for side, rs in rows.items():
        pose = np.array([r["pose_generation_ms"] for r in rs])
        inf = np.array([r["inference_ms"] for r in rs])
        res[side] = {"wall_s": stats([r["wall_time_s"] for r in rs]), "pose_generation_ms": stats(pose),
                     "inference_ms": stats(inf), "pose_minus_inference_ms": stats(pose - inf)}
    for m in ("wall_s", "pose_generation_ms", "pose_minus_inference_ms"):
        res[f"{m}_ratio_new_over_old"] = res["new"][m]["median"] / res["old"][m]["median"]
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"records identical: {same}")
    for m in ("wall_s", "pose_generation_ms", "inference_ms", "pose_minus_inference_ms"):
        o, n = res["old"][m], res["new"][m]
        print(f"{m:26s} baseline {o['median']:8.2f} (p95 {o['p95']:8.2f})   new {n['median']:8.2f} (p95 {n['p95']:8.2f})"
              + (f"   new/old {res[m + '_ratio_new_over_old']:.2f}x" if m + "_ratio_new_over_old" in res else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
