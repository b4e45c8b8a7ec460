"""ArUco calibration of the wrist camera's extrinsics and the workspace centre (section 1.2).

`calibrate(rgb, depth, camera, markers, p_W_workspace)` detects the scenario's markers
(cv2.aruco, sub-pixel corners), estimates their pose by PnP, then refines it with depth: a plane is
fitted to the depth pixels inside each detected marker, each corner's viewing ray is intersected
with that plane, and X_WC is the rigid fit (Kabsch) of those 3D corners to the markers' known world
corners. Depth removes the planar pose ambiguity that a near-frontal single marker has (several
degrees of tilt from corners alone). Without usable depth it falls back to PnP and says so.

The workspace centre follows the source: wc_c = p_ArUco^camera + R_ArUco^camera p_ws^ArUco, and
its pixel is project(wc_c); the extrinsics follow the section's formulas, R_camera^world =
R_ArUco^world (R_ArUco^camera)^T, p_camera^world = p_ArUco^world + R_ArUco^world p_camera^ArUco.

`ArucoCalibrator` wraps it as a LeafSystem. Not finding a marker is a status, never an exception.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_grasp.core import assets
from drake_grasp.core.camera import CameraModel, polygon_window, valid_depth
from drake_grasp.core.station import marker_pose
from drake_grasp.core.triggers import declare_result_state

MIN_PLANE_PIXELS = 60


@dataclass(frozen=True)
class MarkerSpec:
    id: int
    X_WM: RigidTransform
    size: float = assets.MARKER_SIZE

    def corners_M(self) -> np.ndarray:
        """OpenCV's ArUco corner order: top-left, top-right, bottom-right, bottom-left."""
        h = self.size / 2
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def corners_W(self) -> np.ndarray:
        return (self.X_WM.rotation().matrix() @ self.corners_M().T).T + self.X_WM.translation()


@dataclass
class CalibrationResult:
    found: bool
    reason: str = ""
    X_WC: RigidTransform | None = None
    workspace_center_C: np.ndarray | None = None
    workspace_center_px: np.ndarray | None = None
    marker_ids: list = field(default_factory=list)
    method: str = ""  # "corners+depth", "pnp", or "stored" (the GDP's empty-workspace calibration)
    reprojection_px: float | None = None
    corners_px: dict = field(default_factory=dict)  # id -> (4, 2) detected corners
    wall_s: tuple | None = None  # (start, end) perf_counter of the computation, when triggered
    ran: bool = True  # False only for the placeholder before any calibration

    def __deepcopy__(self, memo):
        return self  # replaced, never mutated, in a context


def marker_specs(scenario) -> list[MarkerSpec]:
    return [MarkerSpec(m.id, marker_pose(m)) for m in scenario.markers]


def detect_markers(rgb: np.ndarray) -> dict[int, np.ndarray]:
    """Detected marker corners by id, (4, 2) pixels each, sub-pixel refined."""
    img = np.asarray(rgb)
    gray = cv2.cvtColor(img[:, :, :3], cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, assets.MARKER_DICT)), params)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2).astype(float) for i, c in zip(ids.ravel(), corners)}


def _kabsch(P_from: np.ndarray, P_to: np.ndarray) -> RigidTransform:
    """X such that X @ P_from ~ P_to (least squares, proper rotation)."""
    a, b = P_from.mean(axis=0), P_to.mean(axis=0)
    H = (P_from - a).T @ (P_to - b)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return RigidTransform(RotationMatrix(R), b - R @ a)


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Plane n.p = d through (N, 3) points, robust to outliers (two trimmed SVD passes)."""
    p = points
    for _ in range(2):
        c = p.mean(axis=0)
        _, _, Vt = np.linalg.svd(p - c, full_matrices=False)
        n = Vt[2]
        r = np.abs((p - c) @ n)
        keep = r <= max(3.0 * np.median(r) * 1.4826, 1e-6)
        if keep.sum() < MIN_PLANE_PIXELS // 2:
            return None
        p = p[keep]
    c = p.mean(axis=0)
    _, _, Vt = np.linalg.svd(p - c, full_matrices=False)
    n = Vt[2]
    if n[2] > 0:  # normal towards the camera
        n = -n
    return n, float(n @ c)


def calibrate(
    rgb: np.ndarray,
    depth: np.ndarray | None,
    camera: CameraModel,
    markers: list[MarkerSpec],
    p_W_workspace: np.ndarray,
    use_depth: bool = True,
) -> CalibrationResult:
    detected = detect_markers(rgb)
    known = {m.id: m for m in markers}
    found = {i: c for i, c in detected.items() if i in known}
    if not found:
        if detected:
            return CalibrationResult(False, f"markers {sorted(detected)} detected, none of the scenario's {sorted(known)}")
        return CalibrationResult(False, "no ArUco marker detected in the image (out of view or occluded)")
    ids = sorted(found)
    obj_W = np.vstack([known[i].corners_W() for i in ids])
    img = np.vstack([found[i] for i in ids])
    K = camera.K
    if len(ids) == 1:
        # One square marker: IPPE_SQUARE on its own frame's corners is the well-posed solver.
        m = known[ids[0]]
        ok, rvec, tvec = cv2.solvePnP(m.corners_M(), img, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        pnp_obj = m.corners_M()
    else:
        coplanar = abs(np.linalg.svd(obj_W - obj_W.mean(axis=0), compute_uv=False)[2]) < 1e-6
        flag = cv2.SOLVEPNP_IPPE if coplanar else cv2.SOLVEPNP_SQPNP
        ok, rvec, tvec = cv2.solvePnP(obj_W, img, K, None, flags=flag)
        pnp_obj = obj_W
    if not ok:
        return CalibrationResult(False, "solvePnP failed on the detected corners", marker_ids=ids, corners_px=found)
    rvec, tvec = cv2.solvePnPRefineLM(pnp_obj, img, K, None, rvec, tvec)
    X_CW = RigidTransform(RotationMatrix(cv2.Rodrigues(rvec)[0]), tvec.ravel())
    if len(ids) == 1:
        X_CW = X_CW @ known[ids[0]].X_WM.inverse()  # that was X_CM
    method = "pnp"

    if use_depth and depth is not None:
        d = np.asarray(depth, dtype=float).reshape(camera.height, camera.width)
        P_C, P_W = [], []
        Kinv = np.linalg.inv(K)
        for i in ids:
            # the marker's pixels, eroded by 2, in a window 3 pixels wider than it (the erosion sees
            # the same neighbourhood as over the whole image; the image's edges stay its edges)
            mask, win = polygon_window(found[i], d.shape, pad=3)
            if mask is None:
                continue
            mask = cv2.erode(mask, np.ones((5, 5), np.uint8)).astype(bool) & valid_depth(d[win])
            if mask.sum() < MIN_PLANE_PIXELS:
                continue
            v, u = np.nonzero(mask)
            v, u = v + win[0].start, u + win[1].start
            pts = camera.deproject(np.stack([u, v], axis=1).astype(float), d[v, u])
            plane = _fit_plane(pts)
            if plane is None:
                continue
            n, off = plane
            rays = (Kinv @ np.column_stack([found[i], np.ones(4)]).T).T
            P_C.append(rays * (off / (rays @ n))[:, None])
            P_W.append(known[i].corners_W())
        if P_C:
            X_WC = _kabsch(np.vstack(P_C), np.vstack(P_W))
            X_CW = X_WC.inverse()
            method = "corners+depth"
    X_WC = X_CW.inverse()
    reproj = camera.project((X_CW.rotation().matrix() @ obj_W.T).T + X_CW.translation())
    err = float(np.mean(np.linalg.norm(reproj - img, axis=1)))

    # The source's formulas, from the first detected marker's pose in the camera.
    primary = known[ids[0]]
    X_CM = X_CW @ primary.X_WM
    p_ws_M = primary.X_WM.inverse() @ np.asarray(p_W_workspace, dtype=float)
    wc_C = X_CM.translation() + X_CM.rotation().matrix() @ p_ws_M
    wc_px = camera.project(wc_C) if wc_C[2] > 0 else None
    return CalibrationResult(True, "found", X_WC, wc_C, wc_px, ids, method, err, found)


def stored_result(stored: CalibrationResult, camera: CameraModel, p_W_workspace, reason: str) -> CalibrationResult:
    """The fallback a real cell uses when every marker is hidden: the camera's pose at this GDP as
    calibrated once with an empty workspace (the wrist camera's pose at a GDP is fixed by the arm's
    kinematics, up to its repeatability). The workspace centre is projected through it."""
    X_CW = stored.X_WC.inverse()
    wc_C = X_CW @ np.asarray(p_W_workspace, dtype=float)
    wc_px = camera.project(wc_C) if wc_C[2] > 0 else None
    return CalibrationResult(True, f"markers hidden ({reason}): the GDP's stored calibration", stored.X_WC, wc_C, wc_px,
                             list(stored.marker_ids), "stored", stored.reprojection_px)


class ArucoCalibrator(LeafSystem):
    """rgb_image, depth_image -> X_WC, workspace_center_px, status (a CalibrationResult).

    The estimate is computed in an unrestricted update: periodically when `period` is given;
    once, on the first tick (`trigger_period`) where the "trigger" input exceeds 0.5, when
    `triggered` (the pipeline calibrates once per GDP, when the arm has settled there); and whenever
    `calibrate_now(context)` is called. The "state" output is 0 before, 1 found, -1 not found.

    stored: a found CalibrationResult of this view taken beforehand (an empty workspace, see
    niryo.gdp.stored_calibration), used when no marker is found (method "stored"); None: not
    finding a marker stays a failure.
    """

    def __init__(self, camera: CameraModel, markers: list[MarkerSpec], p_W_workspace, period: float | None = None,
                 use_depth: bool = True, triggered: bool = False, trigger_period: float = 0.01,
                 stored: CalibrationResult | None = None):
        super().__init__()
        if stored is not None and not stored.found:
            raise ValueError("ArucoCalibrator: the stored calibration must be a found one")
        self._stored = stored
        self._camera = camera
        self._markers = list(markers)
        self._p_ws = np.asarray(p_W_workspace, dtype=float)
        self._use_depth = use_depth
        self._rgb = self.DeclareAbstractInputPort("rgb_image", AbstractValue.Make(ImageRgba8U(camera.width, camera.height)))
        self._depth = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(camera.width, camera.height))
        )
        self._state = declare_result_state(self, CalibrationResult(False, "not calibrated yet", ran=False),
                                           self._compute, period, triggered, trigger_period)
        st = {self.all_state_ticket()}
        self.DeclareVectorOutputPort("state", 1, self._calc_state, prerequisites_of_calc=st)
        self.DeclareAbstractOutputPort("X_WC", lambda: AbstractValue.Make(RigidTransform()), self._calc_X,
                                       prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("workspace_center_px", 2, self._calc_px, prerequisites_of_calc=st)
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(CalibrationResult(False)), self._calc_status,
                                       prerequisites_of_calc=st)

    def _compute(self, context) -> CalibrationResult:
        rgb = self._rgb.Eval(context).data
        depth = self._depth.Eval(context).data[:, :, 0] if self._depth.HasValue(context) else None
        result = calibrate(rgb, depth, self._camera, self._markers, self._p_ws, self._use_depth)
        if not result.found and self._stored is not None:
            return stored_result(self._stored, self._camera, self._p_ws, result.reason)
        return result

    def _calc_state(self, context, output):
        r = self._result(context)
        output.SetAtIndex(0, 1.0 if r.found else (-1.0 if r.ran else 0.0))

    def calibrate_now(self, context) -> CalibrationResult:
        """Calibrates from the current images (context: this system's context) and stores it."""
        result = self._compute(context)
        context.get_mutable_abstract_state(int(self._state)).set_value(result)
        return result

    def _result(self, context) -> CalibrationResult:
        return context.get_abstract_state(int(self._state)).get_value()

    def _calc_X(self, context, output):
        r = self._result(context)
        output.set_value(r.X_WC if r.found else RigidTransform())

    def _calc_px(self, context, output):
        r = self._result(context)
        px = r.workspace_center_px if r.found and r.workspace_center_px is not None else [np.nan, np.nan]
        output.SetFromVector(np.asarray(px, dtype=float))

    def _calc_status(self, context, output):
        output.set_value(self._result(context))
