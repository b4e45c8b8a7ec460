"""Which of an object's top-down antipodal candidates hold, by their distance from its centre of mass.

    python benchmarks/hold_offsets.py OBJECT [--pose K] [--n N] [--workers W]

OBJECT is a catalogue name or an object-library entry (DRAKE_GRASP_OBJECTS). Candidates are drawn
as in benchmarks/hold_fraction.py: 3000 surface samples (seed 0), approached from above in rest
pose K, the closing axis within 15 degrees of horizontal; N of them (seed 0) are executed in
core.holds' gripper-only test (close at the pipeline's force, lift, the +-140 degree sweep). Each
is binned by its centre's offset from the centre of mass along the object's longest axis. Writes
benchmarks/hold_offsets_OBJECT_K.json.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_grasp.core.antipodal import sample_antipodal
from drake_grasp.core.holds import hold_labels
from drake_grasp.core.objects import get_object

BINS_CM = (-10, -4, -2, 0, 2, 4, 10)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("object")
    p.add_argument("--pose", type=int, default=0)
    p.add_argument("--n", type=int, default=96)
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args(argv)
    m = get_object(a.object)
    rp = m.rest_poses[a.pose]
    g = sample_antipodal(m, 3000, np.random.default_rng(0))
    d_O = RotationMatrix(RollPitchYaw(rp.rpy)).matrix().T @ np.array([0.0, 0.0, -1.0])  # straight down, in O
    ok = np.nonzero(np.abs(g.axis @ d_O) <= math.sin(math.radians(15)))[0]
    pick = np.random.default_rng(0).choice(ok, size=min(a.n, len(ok)), replace=False)
    t0 = time.time()
    lab = hold_labels(m, g.center[pick], g.axis[pick], d_O, g.width[pick], workers=a.workers)
    vertices = np.asarray(m.vertices)
    axis = int(np.argmax(vertices.max(0) - vertices.min(0)))
    offset_cm = (g.center[pick][:, axis] - np.asarray(m.com_O)[axis]) * 100
    bins = []
    for lo, hi in zip(BINS_CM[:-1], BINS_CM[1:]):
        sel = (offset_cm >= lo) & (offset_cm < hi)
        bins.append({"offset_cm": [lo, hi], "tested": int(sel.sum()), "held": int(lab["held"][sel].sum())})
        print(f"offset along the longest axis [{lo:+d}, {hi:+d}) cm: held {bins[-1]['held']}/{bins[-1]['tested']}")
    out = {"object": a.object, "pose": rp.name, "candidates": int(len(ok)), "tested": int(len(pick)),
           "held": int(lab["held"].sum()), "longest_axis_O": axis, "s": round(time.time() - t0, 1), "bins": bins}
    print(f"{a.object} {rp.name}: {out['held']}/{out['tested']} held ({out['candidates']} candidates), {out['s']} s")
    Path(__file__).with_name(f"hold_offsets_{a.object}_{a.pose}.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
