"""Capture bundles: what the wrist camera saw from a GDP, on disk, for offline work.

A bundle folder holds
    rgb.png            colour image (8-bit)
    depth.npy          depth in metres (float32; 0 = missing or too close, inf = too far)
    depth_mm.png       the same depth in millimetres (uint16; 0 = missing, too close or too far)
    camera.json        intrinsics (width, height, fx, fy, cx, cy)
    calibration.json   the ArUco estimate: found, reason, X_WC (4x4), workspace centre (camera
                       frame and pixel), marker ids, method; plus the simulated truth X_WC_true
    overlay.png        rgb with marker corners and axes, the workspace square and its centre
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform

from drake_grasp.niryo.aruco import CalibrationResult, MarkerSpec
from drake_grasp.core.camera import CameraModel, valid_depth
from drake_grasp.core.errors import DrakeGraspError

BUNDLE_FILES = ("rgb.png", "depth.npy", "depth_mm.png", "camera.json", "calibration.json", "overlay.png")


class BundleError(DrakeGraspError, ValueError):
    """A capture bundle that cannot be read (the message names the file)."""


def draw_overlay(rgb, camera: CameraModel, result: CalibrationResult, markers: list[MarkerSpec], workspace_center,
                 workspace_size: float) -> np.ndarray:
    """BGR overlay image for the calibration (what a user checks first)."""
    img = cv2.cvtColor(np.ascontiguousarray(rgb[:, :, :3]), cv2.COLOR_RGB2BGR)
    for i, c in result.corners_px.items():
        cv2.polylines(img, [np.round(c).astype(np.int32)], True, (0, 200, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"id {i}", tuple(np.round(c[0]).astype(int) + [0, -6]), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 200, 0), 1, cv2.LINE_AA)
    if result.found:
        X_CW = result.X_WC.inverse()
        for m in markers:
            if m.id not in result.corners_px:
                continue
            X_CM = X_CW @ m.X_WM
            rvec = cv2.Rodrigues(X_CM.rotation().matrix())[0]
            cv2.drawFrameAxes(img, camera.K, None, rvec, X_CM.translation(), m.size * 0.6, 2)
        h = workspace_size / 2
        cx, cy = workspace_center[:2]
        sq = np.array([[cx - h, cy - h, 0], [cx + h, cy - h, 0], [cx + h, cy + h, 0], [cx - h, cy + h, 0]])
        P = (X_CW.rotation().matrix() @ sq.T).T + X_CW.translation()
        if np.all(P[:, 2] > 0):
            cv2.polylines(img, [np.round(camera.project(P)).astype(np.int32)], True, (255, 120, 0), 1, cv2.LINE_AA)
        if result.workspace_center_px is not None:
            u, v = np.round(result.workspace_center_px).astype(int)
            cv2.circle(img, (int(u), int(v)), 5, (0, 0, 255), -1, cv2.LINE_AA)
    else:
        cv2.putText(img, f"not found: {result.reason}", (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1)
    return img


def _X_json(X: RigidTransform | None):
    return None if X is None else X.GetAsMatrix4().tolist()


def write_bundle(out: Path, rgb, depth, camera: CameraModel, result: CalibrationResult, markers, workspace_center,
                 workspace_size, X_WC_true: RigidTransform | None = None, extra: dict | None = None) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / "rgb.png"), cv2.cvtColor(np.ascontiguousarray(rgb[:, :, :3]), cv2.COLOR_RGB2BGR))
    depth = np.asarray(depth, dtype=np.float32)
    np.save(out / "depth.npy", depth)
    mm = np.where(valid_depth(depth), np.clip(np.round(depth * 1000.0), 0, 65535), 0).astype(np.uint16)
    cv2.imwrite(str(out / "depth_mm.png"), mm)
    (out / "camera.json").write_text(json.dumps(camera.as_dict(), indent=2))
    cal = {
        "found": result.found,
        "reason": result.reason,
        "method": result.method,
        "marker_ids": result.marker_ids,
        "X_WC": _X_json(result.X_WC),
        "workspace_center_C": None if result.workspace_center_C is None else list(map(float, result.workspace_center_C)),
        "workspace_center_px": None if result.workspace_center_px is None else list(map(float, result.workspace_center_px)),
        "workspace_center_W": list(map(float, workspace_center)),
        "workspace_size": workspace_size,
        "reprojection_px": result.reprojection_px,
        "X_WC_true": _X_json(X_WC_true),
        **(extra or {}),
    }
    (out / "calibration.json").write_text(json.dumps(cal, indent=2))
    cv2.imwrite(str(out / "overlay.png"), draw_overlay(rgb, camera, result, markers, workspace_center, workspace_size))
    return out


@dataclass
class Bundle:
    rgb: np.ndarray  # RGB uint8
    depth: np.ndarray  # float32 metres
    camera: CameraModel
    calibration: dict
    X_WC: RigidTransform | None
    path: Path


def read_bundle(path) -> Bundle:
    """Reads a bundle; a missing or malformed file raises BundleError naming it."""
    path = Path(path)
    if not path.is_dir():
        raise BundleError(f"{path}: not a bundle folder (expected the output of `drake-grasp capture`)")
    for name in ("rgb.png", "depth.npy", "camera.json", "calibration.json"):
        if not (path / name).is_file():
            raise BundleError(f"{path / name}: missing from the bundle")
    bgr = cv2.imread(str(path / "rgb.png"), cv2.IMREAD_COLOR)
    if bgr is None:
        raise BundleError(f"{path / 'rgb.png'}: not a readable image")
    try:
        depth = np.load(path / "depth.npy")
    except Exception as e:
        raise BundleError(f"{path / 'depth.npy'}: unreadable ({e})") from None
    try:
        cam = json.loads((path / "camera.json").read_text())
        camera = CameraModel(int(cam["width"]), int(cam["height"]), float(cam["fx"]), float(cam["fy"]),
                             float(cam["cx"]), float(cam["cy"]))
    except (KeyError, ValueError, TypeError, UnicodeDecodeError) as e:
        raise BundleError(f"{path / 'camera.json'}: bad or missing field ({e})") from None
    try:
        cal = json.loads((path / "calibration.json").read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise BundleError(f"{path / 'calibration.json'}: not JSON ({e})") from None
    if bgr.shape[:2] != (camera.height, camera.width) or depth.shape != (camera.height, camera.width):
        raise BundleError(f"{path}: rgb {bgr.shape[:2]} / depth {depth.shape} do not match camera.json "
                          f"{camera.height}x{camera.width}")
    if not isinstance(cal, dict):
        raise BundleError(f"{path / 'calibration.json'}: expected a JSON object, got {type(cal).__name__}")
    try:
        X = RigidTransform(np.array(cal["X_WC"], dtype=float)) if cal.get("X_WC") else None
        centre = cal.get("workspace_center_px")
        if centre is not None and (len(centre) != 2 or not np.all(np.isfinite(np.asarray(centre, dtype=float)))):
            raise ValueError(f"workspace_center_px {centre!r} is not a pixel (u, v)")
    except (ValueError, TypeError, RuntimeError) as e:
        raise BundleError(f"{path / 'calibration.json'}: bad field ({e})") from None
    return Bundle(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth.astype(np.float32), camera, cal, X, path)
