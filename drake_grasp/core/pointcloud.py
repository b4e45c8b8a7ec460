"""A GPD-style one-shot grasp detector on a single depth image (the visuomotor baseline).

Candidates are sampled on the point cloud (centres on points above the table, 12 hand yaws each)
and scored geometrically for the fixed top-down grasp motion: the pads go down to GRASP_DEPTH
below the highest point near the centre; the points between the fingers at that height (the
object's cross-section along the closing axis) must fit the stroke, both open fingers must come
down in free space, and the cross-section's middle is where the hand is centred. Score: the
narrowest cross-section (closing across the object: antipodal when only its top is seen), centred,
with support between the pads. No learning: ten Pas et al. classify candidates with a CNN; here the geometric
filter stands in for it.
"""

from __future__ import annotations

import math

import numpy as np

from drake_grasp.core import assets
from drake_grasp.core.antipodal import FINGER_THICKNESS, FINGER_WIDTH, MAX_WIDTH
from drake_grasp.core.geometry import wrap_half_turn

YAWS = 12
HALF_OPEN = assets.GRIPPER_MAX_Q
PAD_HALF_HEIGHT = 0.015


def depth_to_world(depth: np.ndarray, camera, X_WC) -> np.ndarray:
    """(N, 3) world points of the valid pixels of a depth image."""
    d = np.asarray(depth, dtype=float)
    v, u = np.nonzero(np.isfinite(d) & (d > 0))
    z = d[v, u]
    p_C = np.column_stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z])
    X = X_WC.GetAsMatrix4()
    return p_C @ X[:3, :3].T + X[:3, 3]


def detect_top_grasps(points_W: np.ndarray, rng, table_z: float = 0.0, candidates: int = 200,
                      grasp_depth: float = 0.02, min_tcp_z: float = 0.017) -> list[tuple[np.ndarray, float]]:
    """Ranked [(hand pose (x, y, θ), score)] of top-down grasps found in the cloud (may be empty)."""
    P = points_W[points_W[:, 2] > table_z + 0.005]
    if len(P) < 10:
        return []
    # bias the centres toward high points (object tops)
    w = P[:, 2] - P[:, 2].min() + 0.01
    centres = P[rng.choice(len(P), size=min(candidates, len(P)), replace=False, p=w / w.sum())]
    out = []
    for c in centres:
        near = P[np.hypot(P[:, 0] - c[0], P[:, 1] - c[1]) < 2 * HALF_OPEN + FINGER_THICKNESS]
        for k in range(YAWS):
            th = -math.pi / 2 + k * math.pi / YAWS
            a = np.array([math.cos(th), math.sin(th)])
            b = np.array([-a[1], a[0]])
            rel = near[:, :2] - c[:2]
            s, t = rel @ a, rel @ b
            slab = np.abs(t) < FINGER_WIDTH / 2
            if not slab.any():
                continue
            top = near[slab & (np.abs(s) < 0.01), 2]
            if len(top) == 0:
                continue
            tcp_z = max(float(top.max()) - grasp_depth, min_tcp_z)
            tip = tcp_z - PAD_HALF_HEIGHT
            solid = slab & (near[:, 2] > tip)
            inner = solid & (np.abs(s) < HALF_OPEN)
            if inner.sum() < 5:
                continue
            # the cross-section must end inside the open hand: the fingers' place is free
            if np.any(solid & (np.abs(s) >= HALF_OPEN) & (np.abs(s) < HALF_OPEN + FINGER_THICKNESS)):
                continue
            smin, smax = s[inner].min(), s[inner].max()
            width = smax - smin
            if width > MAX_WIDTH:
                continue
            mid = 0.5 * (smin + smax)
            # the open fingers come down at mid +- HALF_OPEN: nothing may stand there
            fs = np.abs(s - mid)
            if np.any(solid & (fs > HALF_OPEN - 0.002) & (fs < HALF_OPEN + FINGER_THICKNESS)):
                continue
            # narrowest cross-section first (the closing axis across the object, the antipodal
            # choice when only the top is seen), centred, with some support between the pads
            score = -20.0 * width - 20.0 * abs(mid) + 0.5 * math.log1p(int(inner.sum()))
            centre = c[:2] + mid * a
            out.append((np.array([centre[0], centre[1], float(wrap_half_turn(th))]), float(score)))
    out.sort(key=lambda x: -x[1])
    return out


def grasp_clearance(points_W: np.ndarray, poses: np.ndarray, table_z: float = 0.0, grasp_depth: float = 0.02,
                    min_tcp_z: float = 0.017, min_inner: int = 5) -> np.ndarray:
    """Whether the fixed top-down grasp motion at each hand pose (N, 3) of (x, y, θ) is clear in
    the cloud: the pads go down to `grasp_depth` below the highest point under the TCP axis (the
    TCP `min_tcp_z` above the table where nothing is there), at least `min_inner` points stand
    between the open pads at that height, and none where either open finger comes down. (N,) bool.
    Points outside the view count as free: the test vetoes only what the image shows."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    P = np.asarray(points_W, dtype=float)
    P = P[P[:, 2] > table_z + 0.005]
    if len(P) == 0:
        return np.zeros(len(poses), dtype=bool)
    reach = HALF_OPEN + FINGER_THICKNESS  # the open fingers' outer faces
    a = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])  # closing axis
    dx = P[None, :, 0] - poses[:, None, 0]
    dy = P[None, :, 1] - poses[:, None, 1]
    s = dx * a[:, :1] + dy * a[:, 1:]
    t = dy * a[:, :1] - dx * a[:, 1:]
    slab = (np.abs(t) < FINGER_WIDTH / 2) & (np.abs(s) < reach)
    z = np.broadcast_to(P[None, :, 2], s.shape)
    top = np.where(slab & (np.abs(s) < 0.01), z, -np.inf).max(axis=1)
    tcp_z = np.maximum(top - grasp_depth, table_z + min_tcp_z)
    solid = slab & (z > (tcp_z - PAD_HALF_HEIGHT)[:, None])
    inner = (solid & (np.abs(s) < HALF_OPEN - 0.002)).sum(axis=1)
    fingers = (solid & (np.abs(s) >= HALF_OPEN - 0.002)).any(axis=1)
    return (inner >= min_inner) & ~fingers
