"""Issue 33, point 4: how many of the labels' antipodal candidates hold in core.holds' test.

    python benchmarks/hold_fraction.py [N]     # N sampled candidates per object and rest pose (default 48)

Candidates are drawn as the datasets define them: the friction cone and the stroke, approached from
above in each rest pose, with the closing axis within 15 degrees of horizontal. They are sampled
from 3000 surface samples per catalogue object (seed 0). They are not filtered for finger
clearance, the datasets' other test, so a candidate whose open fingers start inside the object
counts here as not holding. One worker. Writes benchmarks/hold_fraction.json.
"""

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_grasp.core.antipodal import sample_antipodal
from drake_grasp.core.holds import hold_labels
from drake_grasp.core.objects import get_object


def top_down_candidates(model, g, pose: int, n: int, seed: int):
    """(approach d_O, all candidate indices, the n picked with `seed`) among antipodal grasps `g` of
    `model` in rest pose `pose`: approached straight down, closing axis within 15 degrees of horizontal."""
    R_WO = RotationMatrix(RollPitchYaw(model.rest_poses[pose].rpy)).matrix()
    d_O = R_WO.T @ np.array([0.0, 0.0, -1.0])  # straight down, in O
    ok = np.nonzero(np.abs(g.axis @ d_O) <= math.sin(math.radians(15)))[0]
    return d_O, ok, np.random.default_rng(seed).choice(ok, size=min(n, len(ok)), replace=False)


def main(n: int = 48) -> dict:
    out = {}
    for name in ["cube", "cylinder", "sphere", "banana", "drill"]:
        m = get_object(name)
        g = sample_antipodal(m, 3000, np.random.default_rng(0))
        rows = []
        for k, rp in enumerate(m.rest_poses):
            d_O, ok, pick = top_down_candidates(m, g, k, n, seed=k)
            t0 = time.time()
            lab = hold_labels(m, g.center[pick], g.axis[pick], d_O, g.width[pick], workers=1)
            held = lab["held"]
            rows.append({"pose": rp.name, "candidates": int(len(ok)), "tested": int(len(pick)), "held": int(held.sum()),
                         "s_per_grasp": (time.time() - t0) / len(pick),
                         "median_slip_mm_held": float(np.median(lab["slip_m"][held]) * 1000) if held.any() else None})
            print(name, rows[-1], flush=True)
        out[name] = rows
    Path(__file__).with_name("hold_fraction.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 48)
