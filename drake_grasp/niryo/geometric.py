"""Grasps from an object's known geometry: the stand-in detector until the networks exist.

Each catalogue object lists grasp sites (a TCP point, a closing axis, a jaw width) in its own
frame. For a placed object, a site is usable top-down when its closing axis is near horizontal;
the chosen grasp approaches straight down, closes along the site axis, and keeps the fingertips
clear of the table.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from drake_grasp.core import assets
from drake_grasp.core.assets import spatial_inertia
from drake_grasp.core.objects import ObjectModel
from drake_grasp.niryo.planner import Grasp

# Fingertips reach GRIPPER_TCP_Z + 0.015 m past the TCP; keep them 5 mm above the table.
FINGERTIP_BELOW_TCP = (assets.GRIPPER_FINGER_Z0 + 0.055) - assets.GRIPPER_TCP_Z
MIN_TCP_Z = FINGERTIP_BELOW_TCP + 0.005
MAX_AXIS_TILT = 0.35  # |closing axis . world z| above this is not a top-down grasp


def top_down_rotation(axis_W: np.ndarray, p_W: np.ndarray) -> RotationMatrix:
    """R_WG with G z = -world z (approach down) and G y along the horizontal closing axis.

    Of the two signs of the axis, the one that keeps the hand's yaw nearest its natural pose
    (G y perpendicular to the radial direction from the robot base) is taken.
    """
    a = np.array([axis_W[0], axis_W[1], 0.0])
    a /= np.linalg.norm(a)
    radial = np.array([p_W[0], p_W[1], 0.0])
    radial = radial / np.linalg.norm(radial) if np.linalg.norm(radial) > 1e-6 else np.array([1.0, 0, 0])
    natural_y = np.array([-radial[1], radial[0], 0.0])
    if a @ natural_y < 0:
        a = -a
    z = np.array([0.0, 0.0, -1.0])
    x = np.cross(a, z)
    return RotationMatrix(np.column_stack([x, a, z]))


def grasp_candidates(model: ObjectModel, X_WO: RigidTransform) -> list[Grasp]:
    """Top-down grasps from the model's grasp sites, best first (high, near the centre of mass)."""
    # an imported object (core.objects.MeshObject) has no primitives; its O is its centre of mass
    com_O = getattr(model, "com_O", None) if not model.primitives else None
    com_W = X_WO @ (np.asarray(com_O) if com_O is not None else spatial_inertia(model.primitives, model.mass()).get_com())
    scored = []
    for site in model.grasp_sites:
        p_W = X_WO @ np.asarray(site.p_O, dtype=float)
        a_W = X_WO.rotation() @ np.asarray(site.axis_O, dtype=float)
        a_W /= np.linalg.norm(a_W)
        if abs(a_W[2]) > MAX_AXIS_TILT or site.width > 2 * assets.GRIPPER_MAX_Q - 0.01:
            continue
        p = p_W.copy()
        p[2] = max(p[2], MIN_TCP_Z)
        score = p_W[2] - 0.3 * np.linalg.norm(p_W[:2] - com_W[:2]) - 0.1 * abs(a_W[2])
        scored.append((score, Grasp(RigidTransform(top_down_rotation(a_W, p), p), site.width, float(score))))
    scored.sort(key=lambda s: -s[0])
    return [g for _, g in scored]


def grasp_from_geometry(model: ObjectModel, X_WO: RigidTransform) -> Grasp:
    candidates = grasp_candidates(model, X_WO)
    if not candidates:
        raise ValueError(f"no top-down grasp site of {model.name!r} fits this pose")
    return candidates[0]
