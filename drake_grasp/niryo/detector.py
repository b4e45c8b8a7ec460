"""GR-ConvNet grasp detection and grasp pose estimation (sections 1.3 and 1.4), as LeafSystems.

GraspDetector: rgb_image, depth_image, workspace_center_px -> grasps (ranked DetectedGrasp list)
and inference_ms. It crops 224x224 around the workspace-centre pixel (with
ViewConfig(fit_object=True), zoomed out onto an object too large for that crop: niryo.view),
preprocesses exactly as in training, runs the network in an unrestricted update (never in an output
Calc), decodes the maps (Gaussian filtering, local maxima) and maps the rectangles back to image
pixels. Each grasp carries the depth of the nearest surface in and around its rectangle (the source
substitutes z with the lowest value around the grasp centre, so the hand does not drive into the
object or the table) and the depth of the surface around it.

GraspPoseEstimator: grasps, X_WC -> grasp_poses (a list of planner Grasps), G_r = T_rc(T_ci(G_i))
(equation 1): T_ci deprojects the centre at the grasp depth with the intrinsics, T_rc is the
calibrated extrinsics. The approach is the camera's optical axis, the closing axis the rectangle's
angle, the opening the rectangle width at that depth.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_grasp.niryo.planner import GRIPPER_OPEN, Grasp, finger_open_q
from drake_grasp.core.antipodal import FINGERTIP_BEYOND_TCP
from drake_grasp.niryo.rectangles import DEFAULT_RANKING, GraspRectangle, check_ranking
from drake_grasp.niryo.grconvnet import GRConvNet, load_model
from drake_grasp.niryo.heights import DEFAULT_GRASP_HEIGHT, check_grasp_height, tcp_height
from drake_grasp.niryo.preprocess import crop_transform, decode, invert_affine, network_input, transform_rect
from drake_grasp.niryo.runtime import InferenceConfig, runtime_model
from drake_grasp.niryo.view import DEFAULT_VIEW, ViewConfig, fit_view
from drake_grasp.core.camera import CameraModel, polygon_window, valid_depth
from drake_grasp.core.triggers import declare_result_state

from drake_grasp.core.paths import DEFAULT_GRCONVNET as DEFAULT_WEIGHTS
GRASP_DEPTH = 0.015  # how far past the nearest surface the TCP goes (m)
TABLE_CLEARANCE = 0.006  # fingertips stop this far above the surface around the grasp (m)
JAW_MARGIN = 0.012  # the labelled rectangles are this much wider than the object (m)


# The vertical approach from the surface points around the rectangle (issue 33: a tilted view's
# nearest depth on the centre ray is not the top, and a point on that ray at the TCP depth lies
# away from the object horizontally): see vertical_grasp_point.
POINTS_GROW = (1.6, 3.0)  # image window around the rectangle (along its opening, along its jaws)
OBJECT_MIN_HEIGHT = 0.008  # a point this far above the floor belongs to the object (m)
JAW_HALF_WINDOW = 0.02  # half the jaws' extent over which the object is centred between them (m)
MIN_OBJECT_POINTS = 20
JAW_MEASURE = 3.0  # the object's extent along the jaws is measured within this many JAW_HALF_WINDOW
CENTRING_STEPS = 12  # an edge seen inside the window halves the distance to it per step


@dataclass(frozen=True)
class DetectedGrasp:
    rect: GraspRectangle  # image pixels
    depth_near: float  # nearest surface in and around the rectangle (m along the optical axis)
    depth_far: float  # the surface around the grasp (table), m
    # camera-frame surface points in a window around the rectangle (POINTS_GROW), and the surface
    # point seen at the rectangle's centre; None where the depth has none
    points_C: np.ndarray | None = field(default=None, compare=False, repr=False)
    centre_C: np.ndarray | None = field(default=None, compare=False, repr=False)

    def as_dict(self) -> dict:
        return {**self.rect.as_dict(), "depth_near_m": self.depth_near, "depth_far_m": self.depth_far}


@dataclass
class Detection:
    grasps: list = field(default_factory=list)
    inference_ms: float | None = None
    total_ms: float | None = None
    ran: bool = False
    wall_s: tuple | None = None  # (start, end) perf_counter, when triggered
    image: np.ndarray | None = None  # the RGB image the grasps were detected in
    crop_zoom: float | None = None  # the crop's zoom (niryo.view: 1.0 is the source's crop)

    def __deepcopy__(self, memo):
        return self


def grasp_depths(rect: GraspRectangle, depth: np.ndarray, grow: float = 1.2) -> tuple[float, float] | None:
    """(nearest, surrounding) depth within the rectangle grown by `grow`; None if no valid pixel."""
    r = GraspRectangle(rect.x, rect.y, rect.angle, rect.width * grow, max(rect.jaw * grow, 6.0))
    mask, win = polygon_window(r.corners(), depth.shape)
    if mask is None:
        return None
    d = depth[win]
    vals = d[(mask > 0) & valid_depth(d)]
    if vals.size == 0:
        return None
    return float(np.min(vals)), float(np.percentile(vals, 95))


def surface_points(rect: GraspRectangle, depth: np.ndarray, camera: CameraModel, near: float) -> tuple:
    """(points_C, centre_C): the camera-frame surface points in the rectangle's window (grown by
    POINTS_GROW, and along the jaws at least 5 JAW_HALF_WINDOW at the nearest depth `near`, so that
    the object between the jaws is in it from a tilted view) and the surface point at its centre
    (median depth of the 5x5 pixels there)."""
    jaw = max(rect.jaw * POINTS_GROW[1], 5 * JAW_HALF_WINDOW * camera.fx / max(near, 0.05))
    r = GraspRectangle(rect.x, rect.y, rect.angle, rect.width * POINTS_GROW[0], jaw)
    mask, win = polygon_window(r.corners(), depth.shape)
    if mask is None:
        v = u = np.zeros(0, dtype=np.intp)
    else:  # the window's pixels in the full image's row-major order
        v, u = np.nonzero((mask > 0) & valid_depth(depth[win]))
        v, u = v + win[0].start, u + win[1].start
    points = camera.deproject(np.stack([u, v], axis=1).astype(float), depth[v, u]) if u.size else None
    cu, cv_ = int(round(rect.x)), int(round(rect.y))
    patch = depth[max(cv_ - 2, 0):cv_ + 3, max(cu - 2, 0):cu + 3]
    patch = patch[valid_depth(patch)]
    centre = camera.deproject([rect.x, rect.y], float(np.median(patch))) if patch.size else None
    return points, centre


def detect(model: GRConvNet, rgb, depth, center_px, n: int = 5, camera: CameraModel | None = None,
           view: ViewConfig = DEFAULT_VIEW, ranking: str = DEFAULT_RANKING) -> Detection:
    """model: the torch GRConvNet or a runtime model of it (drake_grasp.niryo.runtime); view: where
    the crop goes (niryo.view.fit_view: the source's crop unless the object does not fit in it);
    ranking: how the decoder ranks its peaks (niryo.rectangles.RANKINGS)."""
    t0 = time.perf_counter()
    cfg = model.config
    crop_center, zoom = fit_view(depth, center_px, cfg.size, view)
    M = crop_transform(crop_center, cfg.size, 0.0, zoom)
    x = torch.from_numpy(network_input(rgb, depth, M, cfg))[None]
    t1 = time.perf_counter()
    with torch.no_grad():
        out = model(x)
    t2 = time.perf_counter()
    rects, _ = decode(out, cfg, n=n, ranking=ranking)
    Minv = invert_affine(M)
    d = np.asarray(depth, dtype=np.float32)
    grasps = []
    for r in rects:
        r_img = transform_rect(r, Minv)
        depths = grasp_depths(r_img, d)
        if depths is not None:
            pts = surface_points(r_img, d, camera, depths[0]) if camera is not None else (None, None)
            grasps.append(DetectedGrasp(r_img, *depths, *pts))
    return Detection(grasps, (t2 - t1) * 1000, (time.perf_counter() - t0) * 1000, True, None,
                     np.array(rgb[:, :, :3]), zoom)


APPROACHES = ("camera", "vertical")


def grasp_pose(g: DetectedGrasp, camera: CameraModel, X_WC: RigidTransform, approach: str = "camera",
               grasp_height: str = DEFAULT_GRASP_HEIGHT) -> Grasp:
    """Equation 1 for one grasp: image -> camera -> world.

    approach "camera": along the optical axis (the view the rectangle was predicted in; the
    training labels are executable that way). "vertical": straight down through the same point,
    the closing axis laid flat, the TCP height from the surface points around the rectangle
    (`grasp_height`: niryo.heights' rule) and the table around it.
    """
    if approach not in APPROACHES:
        raise ValueError(f"approach must be one of {APPROACHES}, not {approach!r}")
    check_grasp_height(grasp_height)
    z = min(g.depth_near + GRASP_DEPTH, g.depth_far - FINGERTIP_BEYOND_TCP - TABLE_CLEARANCE)
    z = max(z, g.depth_near)  # never stop short of the nearest surface
    uv = [g.rect.x, g.rect.y]
    p_C = camera.deproject(uv, z)
    a = np.array([math.cos(g.rect.angle), -math.sin(g.rect.angle), 0.0])  # closing axis in C
    opening = g.rect.width * z / camera.fx
    width = max(opening - JAW_MARGIN, 0.005)
    if approach == "camera":
        axis_z = np.array([0.0, 0.0, 1.0])
        R_CG = RotationMatrix(np.column_stack([np.cross(a, axis_z), a, axis_z]))
        return Grasp(X_WC @ RigidTransform(R_CG, p_C), width, g.rect.quality)
    R_WC = X_WC.rotation().matrix()
    a_W = R_WC @ a
    a_W[2] = 0.0
    a_W /= np.linalg.norm(a_W)
    p_W = (vertical_grasp_point(g, X_WC, a_W, opening, finger_open_q(width), grasp_height)
           if g.points_C is not None else None)
    if p_W is None:  # no surface points: the centre ray (exact only for a view straight down)
        top = X_WC @ camera.deproject(uv, g.depth_near)
        floor = X_WC @ camera.deproject(uv, g.depth_far)
        p_W = X_WC @ p_C
        p_W[2] = max(top[2] - GRASP_DEPTH, floor[2] + FINGERTIP_BEYOND_TCP + TABLE_CLEARANCE)
    down = np.array([0.0, 0.0, -1.0])
    R_WG = RotationMatrix(np.column_stack([np.cross(a_W, down), a_W, down]))
    return Grasp(RigidTransform(R_WG, p_W), width, g.rect.quality)


def vertical_grasp_point(g: DetectedGrasp, X_WC: RigidTransform, a_W: np.ndarray, opening: float,
                         half_gap: float = GRIPPER_OPEN, grasp_height: str = DEFAULT_GRASP_HEIGHT) -> np.ndarray | None:
    """The TCP position for a vertical approach, from the surface points in world coordinates.

    From a tilted view the centre ray at the nearest depth is not the object's top (the nearest
    surface is the object's near side, so that "top" is too high), and the centre ray at the TCP
    depth passes beside the object (a few millimetres per centimetre of depth error at ~29 deg).
    Here the floor is the low percentile of the window's heights, the object the points above it;
    starting from the surface point seen at the centre, the grasp is centred on the object's
    extent between the jaws (along the closing axis within the opening; along the jaws, within
    JAW_MEASURE JAW_HALF_WINDOW, on the middle of an object whose both ends it sees, or far enough
    from a longer one's visible end that JAW_HALF_WINDOW of it lies either side), until it
    settles; the TCP goes GRASP_DEPTH below the highest object point between
    the jaws, or lower where `grasp_height` is "widest" and the object is widest lower down
    (niryo.heights; half_gap: how far each opened finger is from the centre), its fingertips no
    lower than TABLE_CLEARANCE above the floor. None without object points (the caller falls back
    to the centre ray)."""
    P = (X_WC.rotation().matrix() @ np.asarray(g.points_C, dtype=float).T).T + X_WC.translation()
    if len(P) < MIN_OBJECT_POINTS:
        return None
    floor = float(np.percentile(P[:, 2], 5))
    obj = P[P[:, 2] > floor + OBJECT_MIN_HEIGHT]
    if len(obj) < MIN_OBJECT_POINTS:
        return None
    a2 = np.asarray(a_W[:2], dtype=float)
    b2 = np.array([-a2[1], a2[0]])
    c = (X_WC @ g.centre_C)[:2] if g.centre_C is not None else obj[:, :2].mean(axis=0)
    inside = None
    for _ in range(CENTRING_STEPS):
        d = obj[:, :2] - c
        sa, sb = d @ a2, d @ b2
        reach = JAW_MEASURE * JAW_HALF_WINDOW
        keep = (np.abs(sa) <= opening / 2 + 0.01) & (np.abs(sb) <= reach)
        if keep.sum() < MIN_OBJECT_POINTS:
            break
        inside = keep
        lo, hi = sb[keep].min(), sb[keep].max()
        # along the jaws: the middle of an object whose both ends are in the window; on a longer
        # one, the jaws kept JAW_HALF_WINDOW from a visible end
        ends_seen = lo > -reach + 0.003 and hi < reach - 0.003
        sb_new = (lo + hi) / 2 if ends_seen else float(np.clip(0.0, min(lo + JAW_HALF_WINDOW, (lo + hi) / 2),
                                                               max(hi - JAW_HALF_WINDOW, (lo + hi) / 2)))
        step = a2 * (sa[keep].min() + sa[keep].max()) / 2 + b2 * sb_new
        c = c + step
        if np.linalg.norm(step) < 2e-4:
            break
    if inside is None:
        return None
    d = obj[:, :2] - c
    keep = (np.abs(d @ a2) <= opening / 2 + 0.01) & (np.abs(d @ b2) <= JAW_HALF_WINDOW)
    sel = keep if keep.sum() >= MIN_OBJECT_POINTS else inside
    top = float(np.percentile(obj[sel, 2], 98))
    reach = min(opening / 2 + 0.01, half_gap)  # the window's edge along the closing axis, or the finger
    z = tcp_height(top, GRASP_DEPTH, d[sel] @ a2, obj[sel, 2], reach, grasp_height)
    z = max(z, floor + FINGERTIP_BEYOND_TCP + TABLE_CLEARANCE)
    return np.array([c[0], c[1], z])


class DetectionStage(LeafSystem):
    """The pipeline's detection stage, whatever detects: inputs rgb_image, depth_image,
    workspace_center_px (and trigger); a Detection in abstract state; outputs state (0 before, 1 with
    grasps, -1 with none), grasps, inference_ms. A subclass says how a Detection is computed
    (`_compute`). It runs periodically when `period` is given; once, on the first tick where the
    "trigger" input exceeds 0.5, when `triggered` (wire it to the calibrator's state); and on
    `detect_now(context)`."""

    def __init__(self, camera: CameraModel, period: float | None = None, triggered: bool = False,
                 trigger_period: float = 0.01):
        super().__init__()
        self._camera = camera
        self._rgb = self.DeclareAbstractInputPort("rgb_image", AbstractValue.Make(ImageRgba8U(camera.width, camera.height)))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(camera.width, camera.height)))
        self._center = self.DeclareVectorInputPort("workspace_center_px", 2)
        self._state = declare_result_state(self, Detection(), self._compute, period, triggered, trigger_period)
        st = {self.all_state_ticket()}
        self.DeclareVectorOutputPort("state", 1, self._calc_state, prerequisites_of_calc=st)
        self.DeclareAbstractOutputPort("grasps", lambda: AbstractValue.Make([]), self._calc_grasps,
                                       prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("inference_ms", 1, self._calc_ms, prerequisites_of_calc=st)

    def _compute(self, context) -> Detection:
        raise NotImplementedError

    def _calc_state(self, context, output):
        d = context.get_abstract_state(int(self._state)).get_value()
        output.SetAtIndex(0, 0.0 if not d.ran else (1.0 if d.grasps else -1.0))

    def detect_now(self, context) -> Detection:
        result = self._compute(context)
        context.get_mutable_abstract_state(int(self._state)).set_value(result)
        return result

    def _calc_grasps(self, context, output):
        output.set_value(list(context.get_abstract_state(int(self._state)).get_value().grasps))

    def _calc_ms(self, context, output):
        ms = context.get_abstract_state(int(self._state)).get_value().inference_ms
        output.SetAtIndex(0, np.nan if ms is None else ms)


class GraspDetector(DetectionStage):
    """GR-ConvNet as the detection stage (DetectionStage: its ports, triggering and state)."""

    def __init__(self, camera: CameraModel, model: GRConvNet | None = None, weights=None, n_grasps: int = 5,
                 period: float | None = None, triggered: bool = False, trigger_period: float = 0.01,
                 inference: InferenceConfig | None = None, view: ViewConfig = DEFAULT_VIEW,
                 ranking: str = DEFAULT_RANKING):
        super().__init__(camera, period, triggered, trigger_period)
        self._view = view
        self._ranking = check_ranking(ranking)
        torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
        if model is None:
            model = load_model(weights or DEFAULT_WEIGHTS)
        # a torch module runs as given unless `inference` asks for another runtime; a runtime model
        # (runtime_model(...)) passes through
        self._model = model if inference is None else runtime_model(model, inference)
        self._n = n_grasps

    def _compute(self, context) -> Detection:
        c = self._center.Eval(context)
        if not np.all(np.isfinite(c)):
            return Detection([], None, None, True)  # no calibrated workspace centre: nothing to crop
        rgb = self._rgb.Eval(context).data[:, :, :3]
        depth = self._depth.Eval(context).data[:, :, 0]
        return detect(self._model, rgb, depth, c, self._n, self._camera, self._view, self._ranking)


class GraspPoseEstimator(LeafSystem):
    """grasps (DetectedGrasp list), X_WC -> grasp_poses (Grasp list, rank order kept)."""

    def __init__(self, camera: CameraModel, approach: str = "camera", grasp_height: str = DEFAULT_GRASP_HEIGHT):
        super().__init__()
        if approach not in APPROACHES:
            raise ValueError(f"approach must be one of {APPROACHES}, not {approach!r}")
        self._camera = camera
        self._approach = approach
        self._grasp_height = check_grasp_height(grasp_height)
        self._grasps = self.DeclareAbstractInputPort("grasps", AbstractValue.Make([]))
        self._X = self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractOutputPort("grasp_poses", lambda: AbstractValue.Make([]), self._calc)

    def _calc(self, context, output):
        X_WC = self._X.Eval(context)
        output.set_value([grasp_pose(g, self._camera, X_WC, self._approach, self._grasp_height)
                          for g in self._grasps.Eval(context)])


def draw_grasps(rgb, grasps, best_colour=(0, 0, 255)) -> np.ndarray:
    """BGR image with grasp rectangles (jaw edges green, opening edges red; the top one thicker)."""
    img = cv2.cvtColor(np.ascontiguousarray(np.asarray(rgb)[:, :, :3]), cv2.COLOR_RGB2BGR)
    for k, g in reversed(list(enumerate(grasps))):
        r = g.rect if isinstance(g, DetectedGrasp) else g
        c = np.round(r.corners()).astype(np.int32)
        t = 2 if k == 0 else 1
        cv2.line(img, tuple(c[0]), tuple(c[1]), best_colour if k == 0 else (0, 0, 180), t, cv2.LINE_AA)
        cv2.line(img, tuple(c[2]), tuple(c[3]), best_colour if k == 0 else (0, 0, 180), t, cv2.LINE_AA)
        cv2.line(img, tuple(c[1]), tuple(c[2]), (0, 200, 0), t, cv2.LINE_AA)
        cv2.line(img, tuple(c[3]), tuple(c[0]), (0, 200, 0), t, cv2.LINE_AA)
        cv2.putText(img, f"{k + 1}:{r.quality:.2f}", tuple(c[1] + [3, 0]), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (255, 255, 255), 1, cv2.LINE_AA)
    return img
