"""The Niryo pipeline's grasp detector interface, its registry, and a geometric detector behind it.

A detector is any object with this shape (`GraspDetectorProtocol`):

    name: str
    identity() -> dict       what decides its outputs (weights' SHA-256, parameters): recorded in
                             the campaign config, so a changed detector cannot resume an old campaign
    detect(rgb, depth, camera, center_px) -> list[DetectedGrasp]
        rgb        (H, W, 3) uint8, the colour image
        depth      (H, W) float32, metres along the optical axis (0 or inf: no reading), aligned to rgb
        camera     core.camera.CameraModel: width, height, fx, fy, cx, cy (pixels; OpenCV axes)
        center_px  (2,) the calibrated workspace centre in the image (u, v)
        returns    ranked grasps, best first: niryo.detector.DetectedGrasp(rect, depth_near,
                   depth_far); rect = niryo.rectangles.GraspRectangle in image pixels (centre x, y;
                   angle of the closing axis, rad, counter-clockwise from image x; width = the jaw
                   opening in px; jaw = finger width in px; quality in 0..1); depth_near = nearest
                   surface in and around the rectangle, depth_far = the surface around it (m);
                   `detected_grasp(rect, depth)` fills both from the depth image

`--detector NAME` picks a registered one (REGISTRY: grconvnet, geometric); `--detector
package.module:factory` imports `factory` (a callable returning a detector; called with no arguments)
from the user's own module. The pipeline wraps any detector in `DetectorSystem`, a LeafSystem with
the ports of niryo.detector.GraspDetector (which stays GR-ConvNet's: its outcomes are the reference).
"""

from __future__ import annotations

import importlib
import math
import time
from typing import Callable, Protocol, runtime_checkable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_grasp.core import pointcloud
from drake_grasp.core.antipodal import FINGER_WIDTH
from drake_grasp.core.camera import CameraModel, valid_depth
from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.niryo.detector import JAW_MARGIN, Detection, DetectedGrasp, DetectionStage, grasp_depths
from drake_grasp.niryo.rectangles import GraspRectangle

DEFAULT_DETECTOR = "grconvnet"


class DetectorError(DrakeGraspError, ValueError):
    """A --detector that cannot be made (the message names it and the choices)."""


@runtime_checkable
class GraspDetectorProtocol(Protocol):
    name: str

    def identity(self) -> dict: ...

    def detect(self, rgb: np.ndarray, depth: np.ndarray, camera: CameraModel, center_px) -> list[DetectedGrasp]: ...


def detected_grasp(rect: GraspRectangle, depth: np.ndarray) -> DetectedGrasp | None:
    """A DetectedGrasp for an image rectangle, its depths read from the depth image (None: no valid pixel)."""
    d = grasp_depths(rect, np.asarray(depth, dtype=np.float32))
    return None if d is None else DetectedGrasp(rect, *d)


# ---- GR-ConvNet behind the interface ---------------------------------------------------------------
class GRConvNetDetector:
    """The shipped GR-ConvNet (niryo.detector.detect) as a protocol detector."""

    name = "grconvnet"

    def __init__(self, model=None, weights=None, n_grasps: int = 5, view=None, ranking=None):
        from drake_grasp.niryo.detector import DEFAULT_WEIGHTS
        from drake_grasp.niryo.grconvnet import load_model
        from drake_grasp.niryo.rectangles import DEFAULT_RANKING, check_ranking
        from drake_grasp.niryo.view import DEFAULT_VIEW

        self._view = view or DEFAULT_VIEW
        self._ranking = check_ranking(ranking or DEFAULT_RANKING)
        self._weights = weights or DEFAULT_WEIGHTS
        self._model = model if model is not None else load_model(self._weights)
        self._n = n_grasps

    def identity(self) -> dict:
        from drake_grasp.core.weights import weights_sha256

        return {"name": self.name, "weights_sha256": weights_sha256(self._weights), "view": self._view.as_config(),
                "ranking": self._ranking}

    def detect(self, rgb, depth, camera, center_px):
        from drake_grasp.niryo.detector import detect

        # with the camera: the grasps carry their surface points, as in the pipeline's own stage
        return detect(self._model, rgb, depth, center_px, self._n, camera, self._view, self._ranking).grasps


# ---- the geometric baseline --------------------------------------------------------------------------
class GeometricDetector:
    """Antipodal grasps on the depth image's point cloud, no learning: the table plane is fitted in
    the crop around the workspace centre (RANSAC), the points are expressed in a frame on it (z up
    toward the camera), core.pointcloud.detect_top_grasps scores top-down candidates (the narrowest
    cross-section that fits the stroke with free space for both fingers: antipodal on the seen
    surface), and each is mapped back to an image rectangle."""

    name = "geometric"

    def __init__(self, crop_px: int = 224, stride: int = 2, candidates: int = 200, n_grasps: int = 5, seed: int = 0):
        self.crop_px, self.stride, self.candidates, self.n, self.seed = crop_px, stride, candidates, n_grasps, seed

    def identity(self) -> dict:
        return {"name": self.name, "crop_px": self.crop_px, "stride": self.stride, "candidates": self.candidates,
                "n_grasps": self.n, "seed": self.seed}

    def detect(self, rgb, depth, camera, center_px):
        d = np.asarray(depth, dtype=np.float32)
        h = self.crop_px // 2
        u0, v0 = int(round(center_px[0])), int(round(center_px[1]))
        vs, us = np.mgrid[max(v0 - h, 0):min(v0 + h, d.shape[0]):self.stride,
                          max(u0 - h, 0):min(u0 + h, d.shape[1]):self.stride]
        z = d[vs, us]
        ok = valid_depth(z)
        if ok.sum() < 50:
            return []
        us, vs, z = us[ok], vs[ok], z[ok].astype(float)
        P = np.column_stack([(us - camera.cx) * z / camera.fx, (vs - camera.cy) * z / camera.fy, z])
        rng = np.random.default_rng(self.seed)
        plane = _fit_plane(P, rng)
        if plane is None:
            return []
        R_TC, o = _plane_frame(*plane)
        P_T = (P - o) @ R_TC.T
        found = pointcloud.detect_top_grasps(P_T, rng, table_z=0.0, candidates=self.candidates)
        out = []
        for (x, y, th), score in found:
            if len(out) >= self.n:
                break
            g = self._to_image(P_T, x, y, th, score, R_TC, o, camera, d)
            if g is not None and not any(np.hypot(g.rect.x - q.rect.x, g.rect.y - q.rect.y) < 4 and
                                         abs(math.remainder(g.rect.angle - q.rect.angle, math.pi)) < 0.2 for q in out):
                out.append(g)
        return out

    @staticmethod
    def _to_image(P_T, x, y, th, score, R_TC, o, camera, depth) -> DetectedGrasp | None:
        a = np.array([math.cos(th), math.sin(th), 0.0])
        b = np.array([-a[1], a[0], 0.0])
        rel = P_T[:, :2] - [x, y]
        s, t = rel @ a[:2], rel @ b[:2]
        near = (np.abs(t) < FINGER_WIDTH / 2) & (np.abs(s) < pointcloud.HALF_OPEN)
        if not near.any():
            return None
        top = float(P_T[near, 2].max())
        inner = near & (P_T[:, 2] > top - 0.03)
        width = float(np.ptp(s[inner])) if inner.sum() > 1 else 0.0
        c_C = R_TC.T @ np.array([x, y, top]) + o
        a_C = R_TC.T @ a
        u = camera.fx * c_C[0] / c_C[2] + camera.cx
        v = camera.fy * c_C[1] / c_C[2] + camera.cy
        # the image direction of the closing axis at the grasp centre
        e_C = c_C + 0.01 * a_C
        du = camera.fx * e_C[0] / e_C[2] + camera.cx - u
        dv = camera.fy * e_C[1] / e_C[2] + camera.cy - v
        angle = math.atan2(-dv, du)
        width_px = (width + JAW_MARGIN + 0.004) * camera.fx / c_C[2]
        jaw_px = FINGER_WIDTH * camera.fx / c_C[2]
        quality = 1.0 / (1.0 + math.exp(-score))
        return detected_grasp(GraspRectangle(float(u), float(v), float(angle), float(width_px), float(jaw_px),
                                             float(quality)), depth)


def _fit_plane(P: np.ndarray, rng, iterations: int = 120, tol: float = 0.003):
    """(unit normal toward the camera, offset) of the dominant plane by RANSAC, refined by least squares."""
    best, best_n = None, 0
    for _ in range(iterations):
        i = rng.choice(len(P), 3, replace=False)
        n = np.cross(P[i[1]] - P[i[0]], P[i[2]] - P[i[0]])
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n /= norm
        inl = np.abs((P - P[i[0]]) @ n) < tol
        if inl.sum() > best_n:
            best, best_n = inl, int(inl.sum())
    if best is None or best_n < 30:
        return None
    Q = P[best]
    c = Q.mean(axis=0)
    n = np.linalg.svd(Q - c, full_matrices=False)[2][-1]
    if n[2] > 0:  # toward the camera (its z looks into the scene)
        n = -n
    return n, c


def _plane_frame(n: np.ndarray, c: np.ndarray):
    """R_TC (rows: the table frame's axes in C) and its origin in C: z = n, on the plane at c."""
    x = np.cross([0.0, 1.0, 0.0], n)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross([1.0, 0.0, 0.0], n)
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    return np.vstack([x, y, n]), c


# ---- the registry and user detectors --------------------------------------------------------------
REGISTRY: dict[str, Callable[[], GraspDetectorProtocol]] = {
    "grconvnet": GRConvNetDetector,
    "geometric": GeometricDetector,
}


def make_detector(spec: str) -> GraspDetectorProtocol:
    """A detector from a registered name or a 'package.module:factory' reference."""
    if spec in REGISTRY:
        return REGISTRY[spec]()
    if ":" not in spec:
        raise DetectorError(f"--detector {spec!r}: not a registered detector ({', '.join(REGISTRY)}) nor a "
                            "package.module:factory reference")
    mod_name, _, attr = spec.partition(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise DetectorError(f"--detector {spec!r}: cannot import {mod_name} ({e}); is it on PYTHONPATH?") from None
    factory = getattr(mod, attr, None)
    if not callable(factory):
        raise DetectorError(f"--detector {spec!r}: {mod_name} has no callable {attr!r}")
    det = factory()
    if not isinstance(det, GraspDetectorProtocol):
        raise DetectorError(f"--detector {spec!r}: {attr}() returned a {type(det).__name__}, which lacks "
                            "name, identity() or detect() (see drake_grasp.niryo.detectors)")
    return det


def detector_identity(spec: str) -> dict:
    """What a campaign config records of a detector: its reference and its own identity."""
    return {"spec": spec, **make_detector(spec).identity()}


class DetectorSystem(DetectionStage):
    """Any protocol detector as the pipeline's detection stage (niryo.detector.DetectionStage: the
    ports and Detection state GR-ConvNet's stage has), run once when triggered."""

    def __init__(self, detector: GraspDetectorProtocol, camera: CameraModel, trigger_period: float = 0.01):
        super().__init__(camera, triggered=True, trigger_period=trigger_period)
        self._detector = detector

    def _compute(self, context) -> Detection:
        c = self._center.Eval(context)
        if not np.all(np.isfinite(c)):
            return Detection([], None, None, True)
        rgb = np.array(self._rgb.Eval(context).data[:, :, :3])
        depth = np.array(self._depth.Eval(context).data[:, :, 0])
        t0 = time.perf_counter()
        grasps = list(self._detector.detect(rgb, depth, self._camera, np.asarray(c, dtype=float)))
        ms = (time.perf_counter() - t0) * 1000
        return Detection(grasps, ms, ms, True, None, rgb)


def detector_system(spec: str, camera: CameraModel) -> LeafSystem:
    return DetectorSystem(make_detector(spec), camera)
