"""How many grasps hold tables would test: the downward candidates (closing axis within 15 degrees of
horizontal) of every object of the training pool, per distinct orientation, for the visuomotor
labels (cost.object_grasps, 400 surface samples) and for GR-ConvNet's (niryo.dataset: 3000 surface
samples, seeded by the pool key). About 6 minutes on one core.

    python benchmarks/hold_candidates.py
"""

import zlib

import numpy as np

from drake_grasp.core.antipodal import sample_antipodal
from drake_grasp.core.holds import approach_in_object, candidates
from drake_grasp.core.scene import CATALOGUE_SCALES, object_pools, orientations, resting_pose
from drake_grasp.niryo.dataset import GT_SURFACE_SAMPLES
from drake_grasp.visuomotor.holdtruth import hold_table_items


def main():
    seen, unseen = object_pools(CATALOGUE_SCALES)
    pool = {**seen, **unseen}
    items = hold_table_items(pool)
    n = sum(len(candidates(g, d)) for _, _, g, d in items)
    print(f"visuomotor: {len(pool)} objects, {len(items)} tables, {n} candidates")
    tables = total = 0
    for key, model in pool.items():
        grasps = sample_antipodal(model, GT_SURFACE_SAMPLES, np.random.default_rng(zlib.crc32(key.encode())))
        done = set()
        for rpy in orientations(key, model):
            d = approach_in_object(resting_pose(model, rpy, 0.0, (0.0, 0.0))[:3, :3])
            if d.tobytes() not in done:
                done.add(d.tobytes())
                tables += 1
                total += len(candidates(grasps, d))
    print(f"grconvnet: {len(pool)} objects, {tables} tables, {total} candidates")


if __name__ == "__main__":
    main()
