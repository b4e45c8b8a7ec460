"""How many grasps hold tables would test: the downward candidates (closing axis within 15 degrees of
horizontal) of every object of the training pool, per distinct orientation, for the visuomotor
labels (cost.object_grasps, 400 surface samples) and for GR-ConvNet's (niryo.holds.grasp_set: 3000 surface
samples, seeded by the pool key). About a minute on one core (50 s, 2026-12-22).

    python benchmarks/hold_candidates.py
"""

from drake_grasp.core.holds import candidates, pool_approaches
from drake_grasp.core.scene import CATALOGUE_SCALES, object_pools
from drake_grasp.niryo.holds import grasp_set
from drake_grasp.visuomotor.holdtruth import hold_table_items


def main():
    seen, unseen = object_pools(CATALOGUE_SCALES)
    pool = {**seen, **unseen}
    items = hold_table_items(pool)
    n = sum(len(candidates(g, d)) for _, _, g, d in items)
    print(f"visuomotor: {len(pool)} objects, {len(items)} tables, {n} candidates")
    # GR-ConvNet's own grasp sets; a table's candidates depend on the closing axes alone, which
    # its tested grasps keep (niryo.holds.tested_grasps), so the raw sets count them
    sets = {key: grasp_set(key, model) for key, model in pool.items()}
    approaches = pool_approaches(pool)
    total = sum(len(candidates(sets[key], d)) for key, _, d in approaches)
    print(f"grconvnet: {len(pool)} objects, {len(approaches)} tables, {total} candidates")


if __name__ == "__main__":
    main()
