"""Which of an object's top-down antipodal candidates hold, by their distance from its centre of mass.

    python benchmarks/hold_offsets.py OBJECT [--pose K] [--n N] [--workers W] [--store DIR ...]

OBJECT is a catalogue name or an object-library entry (DRAKE_GRASP_OBJECTS). Candidates are drawn
as in benchmarks/hold_fraction.py (its `top_down_candidates`): 3000 surface samples (seed 0),
approached from above in rest pose K, the closing axis within 15 degrees of horizontal; N of them
(seed 0) are executed in core.holds' gripper-only test (close at the pipeline's force, lift, the
+-140 degree sweep). Each is binned by its centre's offset from the centre of mass along the
object's longest axis. Writes benchmarks/hold_offsets_OBJECT_K.json.

--store DIR (a Niryo campaign folder, GR-ConvNet's campaign): the same bins for the grasps its
trials of OBJECT in pose K executed (each trial's grasp_xyz in the object's frame, the object's pose
rebuilt from the trial's seed), with how many of them were grasped.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from drake_grasp.core.antipodal import object_mesh, sample_antipodal
from drake_grasp.core.assets import spatial_inertia
from drake_grasp.core.holds import hold_labels
from drake_grasp.core.objects import get_object
from hold_fraction import top_down_candidates

BINS_CM = (-10, -4, -2, 0, 2, 4, 10)


def _bins(offset_cm, ok) -> list[dict]:
    out = []
    for lo, hi in zip(BINS_CM[:-1], BINS_CM[1:]):
        sel = (offset_cm >= lo) & (offset_cm < hi)
        out.append({"offset_cm": [lo, hi], "tested": int(sel.sum()), "held": int(ok[sel].sum())})
    return out


def centre_of_mass(m) -> np.ndarray:
    """An imported object's recorded centre of mass; a catalogue object's as its model's inertial
    has it (core.assets.spatial_inertia of its primitives)."""
    if hasattr(m, "com_O"):
        return np.asarray(m.com_O, float)
    return np.asarray(spatial_inertia(m.primitives, m.mass()).get_com(), float)


def executed_offsets(store_dir, name: str, pose: int, axis: int, com) -> tuple[np.ndarray, np.ndarray]:
    """(offsets in cm along `axis` from `com`, grasped) of the grasps the campaign's trials of
    `name` in `pose` executed."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from drake_grasp.core.scenario import resolve_placements
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.niryo.protocol import CAMPAIGN
    from drake_grasp.niryo.trial import TrialConfig, TrialSpec, TrialVariation, trial_scenario

    store = ResultsStore(Path(store_dir) / "results.sqlite", readonly=True)
    try:
        rows = [(json.loads(s), json.loads(r)) for _, s, r, _ in store.rows(CAMPAIGN)]
        variation = TrialVariation(**store.config(CAMPAIGN)["trial"]["variation"])
    finally:
        store.close()
    offsets, grasped = [], []
    for spec, rec in rows:
        if spec["object"] != name or spec["pose"] != pose or not rec["grasp_xyz"]:
            continue
        placement = resolve_placements(trial_scenario(TrialSpec(**spec), TrialConfig(variation=variation)))[0]
        p_O = RigidTransform(RollPitchYaw(placement.rpy), placement.xyz).inverse() @ np.array(rec["grasp_xyz"])
        offsets.append((p_O[axis] - com[axis]) * 100)
        grasped.append(bool(rec["success"]))
    return np.array(offsets), np.array(grasped, dtype=bool)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("object")
    p.add_argument("--pose", type=int, default=0)
    p.add_argument("--n", type=int, default=96)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--store", action="append", default=[], help="a Niryo campaign folder (repeatable)")
    a = p.parse_args(argv)
    m = get_object(a.object)
    g = sample_antipodal(m, 3000, np.random.default_rng(0))
    d_O, ok, pick = top_down_candidates(m, g, a.pose, a.n, seed=0)
    t0 = time.time()
    lab = hold_labels(m, g.center[pick], g.axis[pick], d_O, g.width[pick], workers=a.workers)
    vertices = np.asarray(object_mesh(m)[0])  # a catalogue object's primitives too
    axis = int(np.argmax(vertices.max(0) - vertices.min(0)))
    com = centre_of_mass(m)
    bins = _bins((g.center[pick][:, axis] - com[axis]) * 100, lab["held"])
    for b in bins:
        print(f"offset along the longest axis [{b['offset_cm'][0]:+d}, {b['offset_cm'][1]:+d}) cm: held {b['held']}/{b['tested']}")
    out = {"object": a.object, "pose": m.rest_poses[a.pose].name, "candidates": int(len(ok)), "tested": int(len(pick)),
           "held": int(lab["held"].sum()), "longest_axis_O": axis, "s": round(time.time() - t0, 1), "bins": bins}
    print(f"{a.object} {out['pose']}: {out['held']}/{out['tested']} held ({out['candidates']} candidates), {out['s']} s")
    for d in a.store:
        off, grasped = executed_offsets(d, a.object, a.pose, axis, com)
        out.setdefault("executed", {})[d] = _bins(off, grasped)
        print(f"{d}: executed grasps, grasped / executed per bin:",
              ", ".join(f"[{b['offset_cm'][0]:+d}, {b['offset_cm'][1]:+d}) {b['held']}/{b['tested']}"
                        for b in out["executed"][d]))
    Path(__file__).with_name(f"hold_offsets_{a.object}_{a.pose}.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
