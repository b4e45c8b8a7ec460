"""How often an object's top-down grasps hold with the pads' centre at several depths below its top.

    python benchmarks/grasp_height_holds.py OBJECT [--pose K] [--n N] [--depths D ...] [--workers W]

OBJECT is a catalogue name or an object-library entry (DRAKE_GRASP_OBJECTS). The candidates are
benchmarks/hold_offsets.py's (3000 antipodal surface samples, seed 0; approached straight down in
rest pose K, the closing axis within 15 degrees of horizontal), the first N of those whose centre
is within 3 cm of the centre of mass along the object's longest axis. Each is executed in
core.holds' gripper-only test (close at the pipeline's force, lift, the +-140 degree sweep) at its
own height and with its centre moved to each depth D (m) below the object's top. The pipeline's
"top" rule (niryo.heights) is D = 0.015. Writes benchmarks/grasp_height_OBJECT_K.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_grasp.core.antipodal import object_mesh, sample_antipodal
from drake_grasp.core.holds import hold_labels
from drake_grasp.core.objects import get_object
from hold_fraction import top_down_candidates
from hold_offsets import centre_of_mass


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("object")
    p.add_argument("--pose", type=int, default=0)
    p.add_argument("--n", type=int, default=24)
    p.add_argument("--depths", type=float, nargs="+", default=[0.015, 0.022, 0.03])
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args(argv)
    m = get_object(a.object)
    g = sample_antipodal(m, 3000, np.random.default_rng(0))
    d_O, ok, pick = top_down_candidates(m, g, a.pose, 400, seed=0)
    R = RotationMatrix(RollPitchYaw(m.rest_poses[a.pose].rpy)).matrix()  # O -> the rest pose
    V = np.asarray(object_mesh(m)[0])
    top = float((V @ R.T)[:, 2].max())
    axis = int(np.argmax(V.max(0) - V.min(0)))
    com = centre_of_mass(m)
    off = g.center[pick][:, axis] - com[axis]
    sel = pick[np.abs(off) < 0.03][:a.n]
    out = {"object": a.object, "pose": m.rest_poses[a.pose].name, "tested": int(len(sel)), "rows": []}
    for depth in [None, *a.depths]:
        c = g.center[sel].copy()
        if depth is not None:
            cw = c @ R.T
            cw[:, 2] = top - depth
            c = cw @ R
        t0 = time.time()
        lab = hold_labels(m, c, g.axis[sel], d_O, g.width[sel], workers=a.workers)
        row = {"depth_below_top_m": depth, "held": int(lab["held"].sum()), "s": round(time.time() - t0, 1)}
        out["rows"].append(row)
        where = "each candidate's own height" if depth is None else f"{depth * 100:.1f} cm below the top"
        print(f"{a.object} {out['pose']}: {where}: held {row['held']}/{len(sel)} ({row['s']} s)", flush=True)
    Path(__file__).with_name(f"grasp_height_{a.object}_{a.pose}.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
