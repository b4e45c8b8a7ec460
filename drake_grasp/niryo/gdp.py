"""The three grasp detection poses (definition 2.3) and capturing images from them in physics.

Each GDP is a joint configuration from which the wrist camera sees the whole 15 cm workspace and at
least one marker plate. Perpendicular looks straight down (the public Niryo code's
[0, 0, 0, 0, -1.57, 0]); the lateral ones are mirror images tilted ~29 degrees from vertical, found
by a grid search around the public code's [+-0.5, 0.185, -0.264, -+0.4, -1.4, 0] (which tilts only
23 degrees and cuts the marker off at the image edge). `view_margins()` checks a pose.

`capture_at_gdp()` moves the arm there in the physics simulation (a smooth joint-space motion
tracked by the joint PD actuators), lets it settle, and renders one RGB-D frame.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.trajectories import PiecewisePolynomial
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource

from drake_grasp.core import assets
from drake_grasp.core.camera import CameraModel
from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.station import (
    ARM_VELOCITY_LIMITS,
    make_arm_control_plant,
    make_station,
    set_initial_arm_positions,
    X_GRIPPER_CAMERA,
    X_TOOL_GRIPPER,
)
from drake_grasp.niryo.aruco import calibrate, marker_specs
from drake_grasp.niryo.planner import smoothstep

GRASP_DETECTION_POSES = {
    "right": (-0.65, 0.30, -0.40, 0.50, -1.50, 0.0),
    "perpendicular": (0.0, 0.0, 0.0, 0.0, -1.57, 0.0),
    "left": (0.65, 0.30, -0.40, -0.50, -1.50, 0.0),
}
GDP_NAMES = tuple(GRASP_DETECTION_POSES)
SETTLE_S = 0.5


def gdp_positions(name: str) -> np.ndarray:
    try:
        return np.array(GRASP_DETECTION_POSES[name], dtype=float)
    except KeyError:
        raise ValueError(f"unknown grasp detection pose {name!r}; choose one of {list(GRASP_DETECTION_POSES)}") from None


def camera_pose_at(q) -> RigidTransform:
    """X_WC of the wrist camera at arm positions q (kinematics only)."""
    plant = _control_plant()
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, np.asarray(q, dtype=float))
    return plant.GetFrameByName("tool_link").CalcPoseInWorld(ctx) @ X_TOOL_GRIPPER @ X_GRIPPER_CAMERA


_PLANT = None


def _control_plant():
    global _PLANT
    if _PLANT is None:
        _PLANT = make_arm_control_plant()
    return _PLANT


def tilt_deg(X_WC: RigidTransform) -> float:
    """Angle between the optical axis and straight down."""
    return math.degrees(math.acos(np.clip(-X_WC.rotation().matrix()[2, 2], -1, 1)))


def view_margins(q, scenario, camera: CameraModel | None = None) -> dict:
    """Pixels between the image border and the workspace corners / each marker plate's corners
    (negative = out of view), and the tilt, at arm positions q."""
    camera = camera or CameraModel.from_config(scenario.camera)
    X_CW = camera_pose_at(q).inverse()
    cx, cy = scenario.workspace.center
    h = scenario.workspace.size / 2
    ws = np.array([[cx + sx * h, cy + sy * h, 0.0] for sx in (-1, 1) for sy in (-1, 1)])

    def margin(P_W):
        P_C = (X_CW.rotation().matrix() @ P_W.T).T + X_CW.translation()
        if np.any(P_C[:, 2] <= 0):
            return -1e9
        uv = camera.project(P_C)
        return float(np.min(np.minimum.reduce([uv[:, 0], camera.width - 1 - uv[:, 0], uv[:, 1], camera.height - 1 - uv[:, 1]])))

    plate = assets.MARKER_SIZE / 2 + assets.MARKER_MARGIN
    markers = {}
    for m in marker_specs(scenario):
        corners = np.array([[sx * plate, sy * plate, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
        markers[m.id] = margin((m.X_WM.rotation().matrix() @ corners.T).T + m.X_WM.translation())
    return {"workspace": margin(ws), "markers": markers, "tilt_deg": tilt_deg(camera_pose_at(q))}


@dataclass
class Capture:
    gdp: str
    rgb: np.ndarray  # (H, W, 3) uint8, RGB
    depth: np.ndarray  # (H, W) float32 metres (0 = missing/too close, inf = too far)
    camera: CameraModel
    X_WC_true: RigidTransform  # the simulated camera pose when the frame was rendered
    q: np.ndarray  # measured arm positions
    sim_time_s: float


def joint_move(q0, q1, t0: float = 0.0, speed_fraction: float = 0.4, knots: int = 25) -> PiecewisePolynomial:
    """A smooth (minimum-jerk) joint-space path from q0 to q1 within a fraction of the velocity limits."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    T = max(float(np.max(1.875 * np.abs(q1 - q0) / (speed_fraction * ARM_VELOCITY_LIMITS))), 0.2)
    ts = np.linspace(0.0, T, knots)
    Q = np.column_stack([q0 + smoothstep(t / T) * (q1 - q0) for t in ts])
    return PiecewisePolynomial.FirstOrderHold(ts + t0, Q)


def capture_at_gdp(gdp, scenario, meshcat=None) -> Capture:
    """Moves the arm from the scenario's initial positions to `gdp` (a GDP name, or 6 joint
    positions) in physics, settles, and renders one frame."""
    if isinstance(gdp, str):
        q_target = gdp_positions(gdp)
    else:
        q_target, gdp = np.asarray(gdp, dtype=float), "custom"
    if not scenario.camera.enabled:
        raise ValueError("capture needs the scenario's camera enabled (camera.enabled: true)")
    station = make_station(scenario, meshcat=meshcat)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    path = joint_move(scenario.initial_arm_positions, q_target)
    src = builder.AddSystem(TrajectorySource(path))
    builder.Connect(src.get_output_port(), station.diagram.GetInputPort("arm.position"))
    grip = builder.AddSystem(ConstantVectorSource([assets.GRIPPER_MAX_Q]))
    builder.Connect(grip.get_output_port(), station.diagram.GetInputPort("gripper.position"))
    builder.ExportOutput(station.diagram.GetOutputPort("camera.rgb_image"), "rgb")
    builder.ExportOutput(station.diagram.GetOutputPort("camera.depth_image"), "depth")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    set_initial_arm_positions(station, context)
    sim = Simulator(diagram, context)
    sim.AdvanceTo(path.end_time() + SETTLE_S)
    rgb = np.array(diagram.GetOutputPort("rgb").Eval(context).data[:, :, :3])
    depth = np.array(diagram.GetOutputPort("depth").Eval(context).data[:, :, 0])
    plant = station.plant
    pc = plant.GetMyContextFromRoot(context)
    X_WB = plant.EvalBodyPoseInWorld(pc, plant.GetBodyByName("base", station.gripper))
    return Capture(
        gdp, rgb, depth, CameraModel.from_sensor(station.camera), X_WB @ X_GRIPPER_CAMERA,
        plant.GetPositions(pc, station.arm), context.get_time(),
    )


def calibration_errors(result, capture: Capture, p_W_workspace) -> dict:
    """The estimate against the simulated truth: translation (mm), rotation (deg), centre (px)."""
    out = {"found": bool(result.found), "translation_error_mm": None, "rotation_error_deg": None,
           "centre_error_px": None}
    if not result.found:
        return out
    X_true = capture.X_WC_true
    dX = result.X_WC.inverse() @ X_true
    out["translation_error_mm"] = float(np.linalg.norm(result.X_WC.translation() - X_true.translation()) * 1000)
    out["rotation_error_deg"] = float(np.degrees(dX.rotation().ToAngleAxis().angle()))
    if result.workspace_center_px is not None:
        px_true = capture.camera.project(X_true.inverse() @ np.asarray(p_W_workspace, dtype=float))
        out["centre_error_px"] = float(np.linalg.norm(np.asarray(result.workspace_center_px) - px_true))
    return out


def perturbed_gdp(q, repeatability_m: float, rng: np.random.Generator) -> np.ndarray:
    """q plus the arm's repeatability error, in joint space: a random direction of the six joints,
    scaled so that the camera moves a uniformly drawn fraction of `repeatability_m` (the camera's
    displacement per radian along that direction from the kinematics)."""
    q = np.asarray(q, dtype=float)
    if repeatability_m <= 0:
        return q.copy()
    d = rng.standard_normal(6)
    d /= np.linalg.norm(d)
    h = 1e-4
    per_rad = np.linalg.norm(camera_pose_at(q + h * d).translation() - camera_pose_at(q).translation()) / h
    return q + d * (repeatability_m * rng.uniform() / max(per_rad, 1e-6))


_STORED = {}


def stored_calibration(gdp: str, scenario):
    """The camera's calibration at `gdp` taken once with an empty workspace (the scenario's markers,
    camera and workspace, no object, seed 0), as a real cell does before its runs: cached per
    process and per setting. Raises CalibrationUnavailable where even the empty view finds no marker."""
    empty = copy.deepcopy(scenario)
    empty.objects, empty.seed = [], 0
    key = (gdp, repr(empty.markers), repr(empty.camera), repr(empty.workspace), repr(empty.initial_arm_positions))
    if key not in _STORED:
        _, result, _ = calibrate_gdp(gdp, empty)
        if not result.found:
            raise CalibrationUnavailable(f"no stored calibration at the {gdp} GDP: {result.reason}")
        _STORED[key] = result
    return _STORED[key]


class CalibrationUnavailable(DrakeGraspError):
    """A GDP from which even the empty workspace shows no marker."""


def calibrate_gdp(gdp: str, scenario, use_depth: bool = True):
    """Capture at `gdp`, calibrate, and compare with the truth: (capture, result, errors)."""
    capture = capture_at_gdp(gdp, scenario)
    p_ws = np.array([*scenario.workspace.center, 0.0])
    result = calibrate(capture.rgb, capture.depth, capture.camera, marker_specs(scenario), p_ws, use_depth)
    return capture, result, calibration_errors(result, capture, p_ws)
