"""Ground truth that holds, for the visuomotor labels (issue 33, point 4; docs/studies/hold_truth.md).

`cost.true_grasps(scene, holds=HoldChecked(DIR))` keeps, of a scene's true grasps, those that held
in core.holds' gripper-only physics test, read from the hold tables in DIR
(`drake-grasp holds build visuomotor`). A table covers one object in one orientation (the
downward approach in the object's frame); `hold_table_items` lists the tables a pool of objects
needs. The tested grasp is the true grasp at its centre ("centre") or where the trial's fixed
grasp motion closes at its (x, y, θ) ("executed", `executed_grasps`: what dataset --holds reads by
default).

A module of its own: it reads the controller's settings (visuomotor.config, which imports cost).
"""

from __future__ import annotations

import math

import numpy as np

from drake_grasp.core.antipodal import AntipodalGrasps
from drake_grasp.core.objects import ObjectModel
from drake_grasp.visuomotor.cost import object_grasps

_EXECUTED: dict = {}


HEIGHTS = ("centre", "executed")  # where the hold test closes the jaws (HoldChecked.height)


def executed_grasps(model: ObjectModel, grasps: AntipodalGrasps, approach_O) -> AntipodalGrasps:
    """The grasps as the trial's fixed grasp motion executes them, for an object whose downward
    approach in its frame is approach_O (core.holds.executed_grasps with the controller's
    settings, `controller._stop`): the pads' centre grasp_depth_m below the highest surface within
    the grasp window under the TCP (its footprint at the stop distance, a circle), at least
    min_tcp_z_m above the table. The jaws open fully: at another height the object's extent along
    the closing axis is not the contacts' width (the trial's adaptive pre-shape opens to what the
    image shows there)."""
    from drake_grasp.core.antipodal import MAX_WIDTH
    from drake_grasp.core.holds import executed_grasps as executed
    from drake_grasp.visuomotor.config import ControllerConfig
    from drake_grasp.visuomotor.station import FOV_DEG, IMAGE_SIZE

    c = ControllerConfig()
    fx = (IMAGE_SIZE / 2) / math.tan(math.radians(FOV_DEG) / 2)
    radius = c.grasp_window_px / fx * c.stop_distance_m  # the window's half-size on the object
    ring = np.array([(0.0, 0.0)] + [(radius * math.cos(a), radius * math.sin(a))
                                    for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)])

    def window(axes, widths):  # the same circle whatever the grasp
        return np.broadcast_to(ring, (len(axes), len(ring), 2))

    return executed(model, grasps, approach_O, window, c.grasp_depth_m, c.min_tcp_z_m,
                    lambda w: np.full(len(w), MAX_WIDTH))


class HoldChecked:
    """Ground truth that holds (issue 33, point 4): of an object's true grasps, only those that held
    in the gripper-only physics test (core.holds), read from the hold tables in `cache_dir`
    (`drake-grasp holds build visuomotor --out DIR` builds them; a missing one raises
    core.holds.MissingHoldTable)."""

    def __init__(self, cache_dir, n_samples: int = 400, test=None, height: str = "centre"):
        from drake_grasp.core.holds import HoldTest

        if height not in HEIGHTS:
            raise ValueError(f"height must be one of {HEIGHTS}, not {height!r}")
        self.cache_dir, self.n_samples, self.test = str(cache_dir), n_samples, test or HoldTest()
        self.height = height
        self._masks: dict = {}
        self._known: dict = {}

    SNAP_DEG = 5.0  # a settled or pushed object tilted this little from an orientation uses its table

    def mask(self, model: ObjectModel, X_WO: np.ndarray) -> np.ndarray:
        """(N,) bool over object_grasps(model): held when approached straight down in this pose (the
        table of the dataset orientation nearest to it, within SNAP_DEG; MissingHoldTable beyond)."""
        from drake_grasp.core.holds import MissingHoldTable, approach_in_object, hold_mask

        d = self._snap(model, approach_in_object(np.asarray(X_WO)[:3, :3]))
        if d is None:
            raise MissingHoldTable(f"{model.name}: its pose is more than {self.SNAP_DEG:g} degrees from every "
                                   "orientation the hold tables are built for")
        key = (model.name, model.primitives, d.tobytes())
        if key not in self._masks:
            self._masks[key] = hold_mask(model, tested_grasps(model, d, self.n_samples, self.height), d,
                                         self.cache_dir, self.test)
        return self._masks[key]

    def _snap(self, model: ObjectModel, d: np.ndarray):
        from drake_grasp.core.holds import approach_in_object
        from drake_grasp.core.scene import AXIS_ORIENTATIONS, resting_pose

        k = (model.name, model.primitives)
        known = self._known.get(k)
        if known is None:
            rpys = [r.rpy for r in (model.rest_poses or ())] + list(AXIS_ORIENTATIONS)
            known = self._known[k] = [approach_in_object(resting_pose(model, rpy, 0.0, (0.0, 0.0))[:3, :3])
                                      for rpy in rpys]
        best = max(known, key=lambda a: float(a @ d))
        return best if float(best @ d) >= math.cos(math.radians(self.SNAP_DEG)) else None

    def preload(self, pool: dict) -> "HoldChecked":
        """Reads every table the scenes of `pool` need (hold_table_items) into memory, so that a
        copy of this object sent to workers (a local pool or Ray nodes, which need no shared file
        system) never reads cache_dir. MissingHoldTable if one is missing. Returns self."""
        from drake_grasp.core.holds import hold_mask

        for _key, model, grasps, d in hold_table_items(pool, self.n_samples, self.height):
            k = (model.name, model.primitives, d.tobytes())
            if k not in self._masks:
                self._masks[k] = hold_mask(model, grasps, d, self.cache_dir, self.test)
        return self

    def as_config(self) -> dict:
        return {"hold_tables": self.cache_dir, "n_samples": self.n_samples, "height": self.height,
                "test": self.test.as_config()}


def tested_grasps(model: ObjectModel, approach_O, n_samples: int = 400, height: str = "centre") -> AntipodalGrasps:
    """The grasps a hold table tests for this orientation: object_grasps as they are ("centre"), or
    at the height the trial's grasp motion closes ("executed", executed_grasps); same order either way."""
    g = object_grasps(model, n_samples)
    if height == "centre":
        return g
    key = ("executed", model.name, model.primitives, n_samples, np.asarray(approach_O, float).tobytes())
    if key not in _EXECUTED:
        _EXECUTED[key] = executed_grasps(model, g, approach_O)
    return _EXECUTED[key]


def hold_table_items(pool: dict, n_samples: int = 400, height: str = "centre") -> list:
    """[(key, model, grasps, approach_O)]: every table HoldChecked reads for scenes of `pool` (key ->
    model), one per distinct downward approach (core.holds.pool_approaches)."""
    from drake_grasp.core.holds import pool_approaches

    return [(key, model, tested_grasps(model, d, n_samples, height), d) for key, model, d in pool_approaches(pool)]
