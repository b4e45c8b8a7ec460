"""Cost-to-go ground truth of the visuomotor controller (Viereck, ten Pas, Platt).

A hand pose over the table is h = (x, y, θ): the TCP's world x, y (metres) and the yaw of the
fingers' closing axis about world z (radians). The hand approaches straight down. The distance from a
hand pose h to a grasp g is measured in the grasp's own axes (metric version 2):

    d(h, g) = |Δ across| + ALONG_WEIGHT * |Δ along| + ANGLE_WEIGHT * |wrap_{π}(θ_h - θ_g)|

with Δ = (x, y)_h - (x, y)_g split along g's closing axis (cos θ_g, sin θ_g) and across it; the
angle difference is taken modulo π (a parallel-jaw grasp is the same turned by half a turn) and lies
in [0, π/2]. ALONG_WEIGHT = 0.5: a hand off along the closing axis still closes on the object (the
first pad to touch pushes it toward the other); a hand more than a pad's half-width (1 cm) off
across it closes beside the object. ANGLE_WEIGHT = 0.05 m/rad: 1 cm across counts as much as 11
degrees of yaw. (Metric version 1, the labels of controller versions 1-3: |Δxy| + 0.03 m/rad x |Δθ|;
of the 24 static-clutter failures of controller version 3 the final hand was > 1 cm off across in 12
and > 20 degrees off in yaw in 11, `python -m drake_grasp.visuomotor.analysis.stops`, while successes held errors
along the axis of up to 1.6 cm.) The cost-to-go of a
hand pose is its distance to the closest true grasp.

True grasps come from the complete geometry (`antipodal.sample_antipodal`), kept when they are
executable straight down (`antipodal.grasps_in_world`: closing axis horizontal within 15 degrees,
fingers clear of the table and of every object) and reachable by the controller's fixed grasp
motion (contact centre at most REACH below the top of its object).

Offsets (x, y, θ) are expressed in the hand frame: x along the hand's x axis, y along its closing
axis, θ about the approach; `compose` turns a hand pose and offsets into world hand poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_grasp.core.geometry import wrap_half_turn  # noqa: F401  (re-exported)
from drake_grasp.core.antipodal import AntipodalGrasps, grasps_in_world, sample_antipodal
from drake_grasp.core.objects import ObjectModel
from drake_grasp.core.scene import surface_points

METRIC_VERSION = 2  # of hand_distance (recorded in data collections and network configs)
ALONG_WEIGHT = 0.5  # an error along the grasp's closing axis, per metre across it
ANGLE_WEIGHT = 0.05  # metres per radian
REACH = 0.035  # the fixed grasp motion puts the pads' centre at most this far below the object top
NO_GRASP_COST = 0.25  # cost-to-go when the scene holds no true grasp at all (a large distance)
DOWN = np.array([0.0, 0.0, -1.0])


def hand_distance(h, g) -> np.ndarray:
    """Pairwise distances (M, N) from hand poses h (M, 3) to grasps g (N, 3), in each grasp's axes
    (not symmetric: d(h, g) is measured across and along g's closing axis)."""
    h = np.atleast_2d(np.asarray(h, dtype=float))
    g = np.atleast_2d(np.asarray(g, dtype=float))
    dx = h[:, None, 0] - g[None, :, 0]
    dy = h[:, None, 1] - g[None, :, 1]
    c, s = np.cos(g[None, :, 2]), np.sin(g[None, :, 2])
    along = np.abs(dx * c + dy * s)
    across = np.abs(dy * c - dx * s)
    dth = np.abs(wrap_half_turn(h[:, None, 2] - g[None, :, 2]))
    return across + ALONG_WEIGHT * along + ANGLE_WEIGHT * dth


def cost_to_go(h, grasps) -> np.ndarray:
    """Distance (M,) of each hand pose to its closest true grasp (NO_GRASP_COST if there is none)."""
    h = np.atleast_2d(np.asarray(h, dtype=float))
    if len(grasps) == 0:
        return np.full(len(h), NO_GRASP_COST)
    return hand_distance(h, grasps).min(axis=1)


def compose(hand, offsets, wrap: bool = True) -> np.ndarray:
    """World hand poses (K, 3) reached from `hand` (3,) by hand-frame offsets (K, 3). wrap=False
    keeps the yaw continuous (a hand being driven must not turn half a turn at +-90 degrees)."""
    hand = np.asarray(hand, dtype=float)
    o = np.atleast_2d(np.asarray(offsets, dtype=float))
    c, s = math.cos(hand[2]), math.sin(hand[2])
    # The hand's closing axis (its y) points along yaw θ; with z down, its x axis is y x z.
    x_axis = np.array([-s, c])
    y_axis = np.array([c, s])
    xy = hand[:2] + o[:, :1] * x_axis + o[:, 1:2] * y_axis
    th = hand[2] + o[:, 2]
    return np.column_stack([xy, wrap_half_turn(th) if wrap else th])


def relative(hand, poses) -> np.ndarray:
    """Inverse of compose: hand-frame offsets (K, 3) that lead from `hand` to world `poses`."""
    hand = np.asarray(hand, dtype=float)
    p = np.atleast_2d(np.asarray(poses, dtype=float))
    c, s = math.cos(hand[2]), math.sin(hand[2])
    d = p[:, :2] - hand[:2]
    return np.column_stack([d @ np.array([-s, c]), d @ np.array([c, s]), wrap_half_turn(p[:, 2] - hand[2])])


def hand_pose_of(R_WH: np.ndarray, p_WH: np.ndarray) -> np.ndarray:
    """(x, y, θ) of a hand whose rotation has columns x, y (closing axis), z (approach). θ is the
    full yaw of y in (-π, π] (not wrapped: offsets composed with it must use the hand's own axes)."""
    y = R_WH[:, 1]
    return np.array([p_WH[0], p_WH[1], math.atan2(y[1], y[0])])


@dataclass(frozen=True)
class TrueGrasps:
    """The true grasps of a scene: hand poses (N, 3), contact-centre heights (N,), widths (N,) and
    the index of the object each belongs to (N,)."""

    poses: np.ndarray
    z: np.ndarray
    width: np.ndarray
    object_index: np.ndarray

    @classmethod
    def empty(cls) -> "TrueGrasps":
        return cls(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=int))

    def __len__(self) -> int:
        return len(self.poses)

    def of_object(self, k: int) -> "TrueGrasps":
        m = self.object_index == k
        return TrueGrasps(self.poses[m], self.z[m], self.width[m], self.object_index[m])


_CACHE: dict = {}


def object_grasps(model: ObjectModel, n_samples: int = 400) -> AntipodalGrasps:
    """Antipodal grasps of a model in its own frame (cached by name and geometry)."""
    key = (model.name, model.primitives, n_samples)
    if key not in _CACHE:
        _CACHE[key] = sample_antipodal(model, n_samples, np.random.default_rng(0))
    return _CACHE[key]


def object_top(model: ObjectModel, X_WO: np.ndarray) -> float:
    return float((surface_points(model) @ X_WO[:3, :3].T + X_WO[:3, 3])[:, 2].max())


def true_grasps(scene: list[tuple[ObjectModel, np.ndarray]], table_z: float = 0.0,
                n_samples: int = 400, holds=None) -> TrueGrasps:
    """True top-down grasps of every object of a scene [(model, X_WO 4x4)], from complete geometry;
    with `holds` (visuomotor.holdtruth.HoldChecked), only those that held in the gripper-only
    physics test."""
    poses, zs, widths, idx = [], [], [], []
    for k, (model, X_WO) in enumerate(scene):
        G = object_grasps(model, n_samples).transformed(X_WO)
        keep = grasps_in_world(G, lambda c: np.tile(DOWN, (len(c), 1)), scene, table_z=table_z)
        if holds is not None and len(keep):
            keep = keep[holds.mask(model, X_WO)[keep]]
        if len(keep) == 0:
            continue
        top = object_top(model, X_WO)
        keep = keep[G.center[keep, 2] >= top - REACH]
        a = G.axis[keep]
        poses.append(np.column_stack([G.center[keep, :2], wrap_half_turn(np.arctan2(a[:, 1], a[:, 0]))]))
        zs.append(G.center[keep, 2])
        widths.append(G.width[keep])
        idx.append(np.full(len(keep), k))
    if not poses:
        return TrueGrasps(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=int))
    return TrueGrasps(np.vstack(poses), np.concatenate(zs), np.concatenate(widths), np.concatenate(idx))
