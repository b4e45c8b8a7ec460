"""Hold tables over GR-ConvNet's grasp sets (issue 33, point 4; docs/studies/hold_truth.md).

niryo.dataset labels a scene from every antipodal grasp of each object (`grasp_set`:
GT_SURFACE_SAMPLES surface samples, seeded by the pool key) that the gripper can execute. Here
each downward candidate of those sets is tested in core.holds' gripper-only physics scene where
the Niryo pick's vertical approach closes on it (`tested_grasps`), one table per object and
orientation (`hold_table_items`; `drake-grasp holds build grconvnet` builds them).

The tested grasp follows `niryo.detector.vertical_grasp_point` and the planner, without the image:
the grasp's own (x, y) and closing axis laid flat; the TCP GRASP_DEPTH below the highest object
point between the jaws (a window along the closing axis over the opening + 1 cm either side, and
JAW_HALF_WINDOW across it), its fingertips no lower than TABLE_CLEARANCE above the table; each
finger opened to half the width + 2 cm. Not modelled: the pipeline's re-centring of the grasp on
the object's extent between the jaws, and the depth image's noise. The TCP height is the "top"
rule of niryo.heights. The pipeline's default since 2026-12-25, "widest", goes lower where the
object is widest below that height (a round body lying on its side, where "top" holds fewer
grasps, so those tables' labels are conservative there) and down a box's wall seen from a lateral
view (docs/studies/grasp_height.md).
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from drake_grasp.core.antipodal import FINGERTIP_BEYOND_TCP, AntipodalGrasps, sample_antipodal
from drake_grasp.core.objects import ObjectModel

# Surface samples per object for its antipodal grasps. Only grasps whose closing axis is within 15
# degrees of perpendicular to the viewing ray are executable in a view, so sparse sampling (the
# first dataset used 300) leaves whole graspable stretches of a banana or a bar without a label.
GT_SURFACE_SAMPLES = 3000
_TESTED: dict = {}
_SETS: dict = {}


def grconvnet_test():
    """The hold test of GR-ConvNet's tables: core.holds.HoldTest's motions, and its grasp sets'
    near-duplicates sharing one execution. At 3,000 samples many grasps nearly coincide once moved to
    where the pick closes; a grasp within 2 mm and 5 degrees of a tested one takes its label
    (core.holds.share_groups). On the visuomotor tables, where every grasp ran, a label shared that
    way differs from the grasp's own for 1.2 % of grasps (benchmarks/hold_neighbours.py; 10.3 % did
    not hold), about the test's own sensitivity to a millimetre's change."""
    from drake_grasp.core.holds import HoldTest

    return HoldTest(share_radius_m=0.002, share_angle_deg=5.0)


def grasp_set(key: str, model: ObjectModel) -> AntipodalGrasps:
    """Every antipodal grasp of a pool object in its frame, as niryo.dataset labels from (seeded by
    the key, so the same every call; kept for this process: a table per approach reads it again)."""
    k = (key, model.name, model.primitives)
    if k not in _SETS:
        _SETS[k] = sample_antipodal(model, GT_SURFACE_SAMPLES, np.random.default_rng(zlib.crc32(key.encode())))
    return _SETS[k]


def _jaw_window(axes: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """(B, 15, 2): where the pick reads the object's top between the jaws, for grasps with these
    closing axes (laid flat) and widths: 5 points along the axis over the opening (the labelled
    rectangle's, the width + JAW_MARGIN) + 1 cm either side, 3 across it over +-JAW_HALF_WINDOW."""
    from drake_grasp.niryo.detector import JAW_HALF_WINDOW, JAW_MARGIN

    a = np.asarray(axes, float)[:, :2]
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    b = np.column_stack([-a[:, 1], a[:, 0]])
    reach = (np.asarray(widths, float) + JAW_MARGIN) / 2 + 0.01
    along = np.linspace(-1.0, 1.0, 5)[None, :] * reach[:, None]  # (B, 5)
    across = np.linspace(-JAW_HALF_WINDOW, JAW_HALF_WINDOW, 3)  # (3,)
    pts = along[:, :, None, None] * a[:, None, None, :] + across[None, None, :, None] * b[:, None, None, :]
    return pts.reshape(len(a), 15, 2)


def _tested_key(key: str, model: ObjectModel, approach_O) -> tuple:
    return key, model.name, model.primitives, np.asarray(approach_O, float).tobytes()


def tested_grasps(key: str, model: ObjectModel, approach_O) -> AntipodalGrasps:
    """The pool object's grasp set as the Niryo pick's vertical approach executes it, for an
    orientation whose downward approach in the object's frame is approach_O (cached)."""
    from drake_grasp.core.holds import executed_grasps
    from drake_grasp.niryo.detector import GRASP_DEPTH, TABLE_CLEARANCE

    k = _tested_key(key, model, approach_O)
    if k not in _TESTED:
        _TESTED[k] = executed_grasps(model, grasp_set(key, model), approach_O, _jaw_window, GRASP_DEPTH,
                                     FINGERTIP_BEYOND_TCP + TABLE_CLEARANCE, lambda w: np.asarray(w) + 0.02)
    return _TESTED[k]


def _object_tables(job) -> tuple:
    """One pool object's tables: (index, [(approach_O, tested grasps)]), for hold_table_items' map."""
    from drake_grasp.core.holds import pool_approaches

    i, key, model = job
    return i, [(d, tested_grasps(key, model, d)) for _k, _m, d in pool_approaches({key: model})]


def hold_table_items(pool: dict, workers: int = 1, executor: str = "local", address: str | None = None,
                     progress=None) -> list:
    """[(key, model, grasps, approach_O)]: the tables GR-ConvNet's labels need for scenes of `pool`
    (key -> model), one per distinct downward approach (core.holds.pool_approaches), in that order.
    Finding where the pick closes casts rays down on each grasp's window: about 6 s of one core an
    object at 3,000 samples, 8.5 min for the whole pool, so `workers` (a local pool or Ray, as
    core.jobs.map_jobs) share it out object by object; the grasps are the same numbers whatever the
    workers (each object's set is seeded by its key). progress(done, total) counts objects."""
    from drake_grasp.core.jobs import map_jobs

    keyed = list(pool.items())
    found: dict = {}
    jobs = [(i, key, model) for i, (key, model) in enumerate(keyed)]
    for i, tables in map_jobs(_object_tables, jobs, workers, executor=executor, address=address):
        found[i] = tables
        key, model = keyed[i]
        for d, g in tables:  # this process's cache, as a serial call leaves it
            _TESTED.setdefault(_tested_key(key, model, d), g)
        if progress:
            progress(len(found), len(jobs))
    return [(key, model, g, d) for i, (key, model) in enumerate(keyed) for d, g in found[i]]


class HoldDrops:
    """Which of an object's grasps `dataset grconvnet --holds` drops: (key, approach) -> (N,) bool
    over grasp_set, True for a downward candidate that did not hold in its table. A grasp that is
    no downward candidate in that orientation (executable along the viewing ray only) is kept
    unchecked: the gripper-only test approaches straight down. Read once from the tables
    (`check_tables`), so the workers (a local pool or Ray nodes) never read the folder."""

    def __init__(self, drops: dict):
        self._drops = drops

    def __call__(self, key: str, X_WO) -> np.ndarray:
        from drake_grasp.core.holds import MissingHoldTable, approach_in_object

        d = approach_in_object(np.asarray(X_WO)[:3, :3])
        try:
            return self._drops[(key, d.tobytes())]
        except KeyError:
            raise MissingHoldTable(f"{key}: no hold table for the approach {list(d)} (the dataset places objects "
                                   "in core.scene.orientations, which the tables cover)") from None


def check_tables(holds_dir, pool: dict, flag: str = "--holds", objects=(), workers: int = 1,
                 progress=None) -> tuple[dict, HoldDrops]:
    """Before any work: every table GR-ConvNet's labels need for scenes of `pool` is in holds_dir
    (ValueError naming the folder, the missing objects and the command that builds them: with
    `objects`, the dataset's --objects, for those alone). Returns
    what dataset.json records of them (folder, table count, SHA-256 of their contents, the test)
    and the HoldDrops read from them. `workers`, `progress`: hold_table_items' (the grasps the tables
    are keyed by are found first, on a missing folder after its check)."""
    import hashlib
    import io

    from drake_grasp.core.holds import candidates, table_path

    d = Path(holds_dir)
    build = f"drake-grasp holds build grconvnet --out {holds_dir}" + (" --objects " + " ".join(objects) if objects else "")
    if not d.is_dir():
        raise ValueError(f"{flag} {holds_dir}: no such folder; build the tables: {build}")
    test = grconvnet_test()
    every = hold_table_items(pool, workers, progress=progress)
    drops = {(key, np.asarray(a, float).tobytes()): np.zeros(len(g), dtype=bool) for key, _m, g, a in every}
    items = [it for it in every if len(candidates(it[2], it[3]))]  # an orientation with no candidate needs no file
    paths = [table_path(d, m, g, a, test) for _key, m, g, a in items]
    missing = sorted({it[0] for it, path in zip(items, paths) if not path.exists()})
    if missing:
        shown = " ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
        raise ValueError(f"{flag} {holds_dir}: no GR-ConvNet hold tables for {len(missing)} of the pool's {len(pool)} "
                         f"objects ({shown}); build them: {build}")
    h = hashlib.sha256()
    for (key, _m, g, a), path in sorted(zip(items, paths), key=lambda ip: ip[1].name):
        data = path.read_bytes()  # read once: the hash recorded is of the labels used
        h.update(path.name.encode() + data)
        with np.load(io.BytesIO(data)) as z:
            held = z["held"]
        drop = np.zeros(len(g), dtype=bool)
        drop[candidates(g, a)] = ~held  # a table holds its candidates' labels, in their order (core.holds.hold_mask)
        drops[(key, np.asarray(a, float).tobytes())] = drop
    record = {"dir": str(holds_dir), "tables": len(items), "sha256": h.hexdigest(), "test": test.as_config()}
    return record, HoldDrops(drops)
