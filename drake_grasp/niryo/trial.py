"""The Niryo GR-ConvNet pipeline as one Drake diagram, and one trial of its protocol.

    PickPlanner (MOVE_TO_GDP, then WAIT: perceive = 1 once settled)
      -> ArucoCalibrator (triggered by perceive) -> X_WC, workspace_center_px, state
      -> GraspDetector (triggered by the calibrator's state) -> ranked grasps
      -> GraspPoseEstimator (image -> camera -> world) -> grasp poses
      -> GraspSelector (first IK-feasible pre-grasp + grasp, triggered by the detector's state)
      -> PickPlanner.grasp -> pre-grasp, grasp, close, lift, stability sweep, place, open, home
    OutcomeMonitor judges from the plant; every stage's failure ends the trial with a reason.

Failure reasons: marker_not_found, no_grasp_detected, no_ik_feasible_grasp, missed (the jaws
closed on nothing), slipped_on_lift, dropped_in_stability, timeout.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus

from drake_grasp.core.camera import CameraModel, FrameGrabber
from drake_grasp.core.objects import get_object
from drake_grasp.core.outcome import OutcomeMonitor
from drake_grasp.core.scenario import Scenario, scenario_for_object
from drake_grasp.core.station import make_station
from drake_grasp.niryo.aruco import ArucoCalibrator, marker_specs
from drake_grasp.niryo.detector import DEFAULT_WEIGHTS, draw_grasps, grasp_pose, GraspDetector, GraspPoseEstimator
from drake_grasp.niryo.gdp import gdp_positions, perturbed_gdp, stored_calibration
from drake_grasp.niryo.grconvnet import load_model
from drake_grasp.niryo.pick import add_motion_and_judge, initialize_context
from drake_grasp.niryo.planner import PickPhase, PickPlanner
from drake_grasp.niryo.runtime import InferenceConfig, resolve_threads, runtime_model, warm_up
from drake_grasp.niryo.heights import DEFAULT_GRASP_HEIGHT, check_grasp_height
from drake_grasp.niryo.rectangles import DEFAULT_RANKING, check_ranking
from drake_grasp.niryo.selection import GraspSelector
from drake_grasp.niryo.view import DEFAULT_VIEW, ViewConfig

FAILURES = ("marker_not_found", "no_grasp_detected", "no_ik_feasible_grasp", "missed", "slipped_on_lift",
            "dropped_in_stability", "timeout")
_MONITOR_FAILURES = {"close": "missed", "lift": "slipped_on_lift", "stability": "dropped_in_stability"}
MAX_TRIAL_SIM_S = 60.0


@dataclass(frozen=True)
class TrialVariation:
    """How the trials of one scene differ (docs/niryo.md, "The protocol"). Each trial re-places the
    object as a person would: uniform within +-placement_m in x and y and +-placement_deg in yaw
    about the catalogue pose; and each visit of the GDP carries the arm's repeatability error (the
    Niryo One's stated +-0.5 mm) as a joint-space perturbation. All drawn from the trial's seed."""

    placement_m: float = 0.01
    placement_deg: float = 10.0
    arm_repeatability_m: float = 0.0005


@dataclass(frozen=True)
class TrialConfig:
    """What a protocol trial does beyond its spec; recorded in the campaign config.
    stored_calibration: when every marker is hidden, use the GDP's empty-workspace calibration.
    view: where GR-ConvNet's crop goes (niryo.view; the default, DEFAULT_VIEW, is the source's crop
    always, and is left out of as_config so that campaigns stored before the field resume).
    ranking: how GR-ConvNet's decoder ranks its peaks (niryo.rectangles.RANKINGS). Recorded for
    every campaign that runs GR-ConvNet (as_config): campaigns stored before the field ranked by
    "quality" and are another campaign.
    grasp_height: how low the TCP goes on a vertical grasp from GR-ConvNet's surface points
    (niryo.heights.GRASP_HEIGHTS), recorded as the ranking is; campaigns stored before the field
    went GRASP_DEPTH below the top ("top")."""

    variation: TrialVariation = TrialVariation()
    stored_calibration: bool = True
    view: ViewConfig = DEFAULT_VIEW
    ranking: str = DEFAULT_RANKING
    grasp_height: str = DEFAULT_GRASP_HEIGHT

    def __post_init__(self):
        check_ranking(self.ranking)
        check_grasp_height(self.grasp_height)

    def as_config(self, grconvnet: bool = True) -> dict:
        """What the campaign config records under "trial"; grconvnet False (no trial runs GR-ConvNet):
        without the ranking and the grasp height, which such a campaign does not depend on (the
        other detectors' grasps carry no surface points: niryo.detectors)."""
        d = asdict(self)
        if self.view == DEFAULT_VIEW:
            del d["view"]
        if not grconvnet:
            del d["ranking"], d["grasp_height"]
        return d

    @classmethod
    def from_config(cls, d: dict | None) -> "TrialConfig":
        """The TrialConfig a campaign config's "trial" records (as_config's inverse). A campaign
        stored before a field ran with what that field now names: no "view", the source's crop; no
        "ranking", peaks ranked by quality (the decoder before the field); no "grasp_height", "top"."""
        d = d or {}
        return cls(variation=TrialVariation(**d["variation"]) if "variation" in d else TrialVariation(),
                   stored_calibration=bool(d.get("stored_calibration", True)),
                   view=ViewConfig(**d["view"]) if "view" in d else DEFAULT_VIEW,
                   ranking=d.get("ranking", "quality"), grasp_height=d.get("grasp_height", "top"))


DEFAULT_TRIAL = TrialConfig()


@dataclass(frozen=True)
class TrialSpec:
    object: str
    pose: int
    gdp: str
    trial: int
    seed: int
    approach: str = "vertical"
    detector: str = "grconvnet"  # niryo.detectors: a registered name or package.module:factory

    @property
    def key(self) -> str:
        return f"{self.object}/{self.pose}/{self.gdp}/{self.trial}"


@dataclass
class NiryoTrialRecord:
    key: str
    object: str
    pose: str
    pose_index: int
    gdp: str
    trial: int
    seed: int
    approach: str
    success: bool
    completed: bool
    failure: str | None
    phase_reached: str
    inference_ms: float | None
    pose_generation_ms: float | None
    ik_ms: float | None
    grasp_rank: int | None
    grasps_detected: int
    calibration_method: str | None
    sim_time_s: float
    wall_time_s: float
    lift_height_m: float | None = None
    slip_mm: float | None = None
    grasp_xyz: list = field(default_factory=list)
    # the executed grasp beside its TCP position: the jaws' closing axis (the TCP frame's y, world
    # frame) and the jaw width (m) it was planned with; empty / None where no grasp was chosen
    grasp_axis: list = field(default_factory=list)
    grasp_width_m: float | None = None
    image: str | None = None
    crop_zoom: float | None = None  # GR-ConvNet's crop (niryo.view): 1.0 the source's, above 1 zoomed out

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class NiryoSystem:
    diagram: object
    station: object
    planner: PickPlanner
    calibrator: ArucoCalibrator
    detector: GraspDetector
    estimator: GraspPoseEstimator
    selector: GraspSelector
    monitor: OutcomeMonitor
    diff_ik: object
    control_plant: object
    camera: CameraModel
    grabber: FrameGrabber = None


def trial_scenario(spec: TrialSpec, config: TrialConfig | None = None) -> Scenario:
    v = (config or DEFAULT_TRIAL).variation
    s = scenario_for_object(spec.object, spec.pose, spec.seed, jitter_m=v.placement_m, jitter_deg=v.placement_deg)
    s.camera.enabled = True
    s.camera.depth_noise = True
    return s


def trial_gdp(spec: TrialSpec, config: TrialConfig | None = None) -> np.ndarray:
    """The GDP's joint positions as this trial's visit reaches them (the arm's repeatability)."""
    rng = np.random.default_rng([spec.seed, 33])
    return perturbed_gdp(gdp_positions(spec.gdp), (config or DEFAULT_TRIAL).variation.arm_repeatability_m, rng)


def build_niryo_diagram(scenario: Scenario, gdp: str, model, approach: str = "camera", meshcat=None,
                        detector: str | None = None, gdp_q=None, stored_calibration=None,
                        view: ViewConfig = DEFAULT_VIEW, ranking: str = DEFAULT_RANKING,
                        grasp_height: str = DEFAULT_GRASP_HEIGHT) -> NiryoSystem:
    """detector: None = GR-ConvNet (`model`) in niryo.detector.GraspDetector; else a niryo.detectors
    reference (registered name or package.module:factory) run behind the same ports. gdp_q: the joint
    positions the arm goes to (default: the GDP's); stored_calibration: the calibrator's fallback
    (ArucoCalibrator `stored`); view: GR-ConvNet's crop (niryo.view); ranking: its decoder's peak
    ranking (niryo.rectangles.RANKINGS); grasp_height: the vertical approach's TCP height rule
    (niryo.heights)."""
    station = make_station(scenario, meshcat=meshcat)
    sd = station.diagram
    camera = CameraModel.from_sensor(station.camera)
    ws = np.array([*scenario.workspace.center, 0.0])
    b = DiagramBuilder()
    b.AddSystem(sd)
    target = next(iter(station.objects))
    planner, ik, control_plant, monitor = add_motion_and_judge(b, station, PickPlanner(gdp_q=gdp_positions(gdp) if gdp_q is None else np.asarray(gdp_q, dtype=float)), target)
    grab = b.AddSystem(FrameGrabber(camera.width, camera.height))
    grab.set_name("frame_grabber")
    cal = b.AddSystem(ArucoCalibrator(camera, marker_specs(scenario), ws, triggered=True, stored=stored_calibration))
    cal.set_name("aruco_calibrator")
    if detector is None or detector == "grconvnet":
        det = b.AddSystem(GraspDetector(camera, model=model, triggered=True, view=view, ranking=ranking))
    else:  # another detector behind the interface (hook for niryo.detectors)
        from drake_grasp.niryo.detectors import detector_system

        det = b.AddSystem(detector_system(detector, camera))
    det.set_name("grasp_detector")
    est = b.AddSystem(GraspPoseEstimator(camera, approach, grasp_height))
    est.set_name("grasp_pose_estimator")
    gsel = b.AddSystem(GraspSelector(scenario))
    gsel.set_name("grasp_selector")

    # perception chain
    # one frame, rendered once, for every stage (the RealSense handler's image bundle)
    b.Connect(planner.GetOutputPort("perceive"), grab.GetInputPort("trigger"))
    b.Connect(sd.GetOutputPort("camera.rgb_image"), grab.GetInputPort("rgb_image"))
    b.Connect(sd.GetOutputPort("camera.depth_image"), grab.GetInputPort("depth_image"))
    b.Connect(grab.GetOutputPort("state"), cal.GetInputPort("trigger"))
    b.Connect(grab.GetOutputPort("rgb_image"), cal.GetInputPort("rgb_image"))
    b.Connect(grab.GetOutputPort("depth_image"), cal.GetInputPort("depth_image"))
    b.Connect(cal.GetOutputPort("state"), det.GetInputPort("trigger"))
    b.Connect(grab.GetOutputPort("rgb_image"), det.GetInputPort("rgb_image"))
    b.Connect(grab.GetOutputPort("depth_image"), det.GetInputPort("depth_image"))
    b.Connect(cal.GetOutputPort("workspace_center_px"), det.GetInputPort("workspace_center_px"))
    b.Connect(det.GetOutputPort("grasps"), est.GetInputPort("grasps"))
    b.Connect(cal.GetOutputPort("X_WC"), est.GetInputPort("X_WC"))
    b.Connect(est.GetOutputPort("grasp_poses"), gsel.GetInputPort("grasp_poses"))
    b.Connect(sd.GetOutputPort("arm.state"), gsel.GetInputPort("arm.state"))
    b.Connect(det.GetOutputPort("state"), gsel.GetInputPort("trigger"))
    b.Connect(gsel.GetOutputPort("grasp"), planner.GetInputPort("grasp"))
    diagram = b.Build()
    diagram.set_name("niryo_grconvnet_pipeline")
    return NiryoSystem(diagram, station, planner, cal, det, est, gsel, monitor, ik, control_plant, camera, grab)


_MODEL = {}
# Protocol trials run the torch module unless told otherwise: the stored results and the golden
# trials were taken with it, and a dropped object's slip amplifies the ONNX graph's 1e-6 map
# differences (outcomes stay the same; slip_mm moves). InferenceConfig(runtime="onnx") is the fast one.
TRIAL_INFERENCE = InferenceConfig(runtime="torch")


def default_model(inference: InferenceConfig | None = None, weights=None):
    """The shipped GR-ConvNet (or the `weights` file a campaign names), loaded once per process and
    per inference setting, run by the configured runtime (TRIAL_INFERENCE: torch, the reference,
    unless a caller asks for ONNX Runtime; docs/performance.md says why) and warmed up, so that no
    trial pays the first call's cost."""
    inference = inference or TRIAL_INFERENCE
    path = str(weights or DEFAULT_WEIGHTS)
    key = (inference, resolve_threads(inference.threads), path)
    if key not in _MODEL:
        model = runtime_model(load_model(path), inference)
        warm_up(model)
        _MODEL[key] = model
    return _MODEL[key]


def warm_up_camera(station, root_context) -> None:
    """Renders one RGB and one depth frame at set-up, so that the capture in WAIT is not the render
    engine's first frame (~100 ms for a fresh engine against ~30 ms warm here): a streaming camera's
    frame. Rendering reads the context and changes nothing, so no outcome moves; the cost moves to
    the trial's set-up (one warm render is added to the trial)."""
    cam = station.camera
    if cam is None:
        return
    c = cam.GetMyContextFromRoot(root_context)
    cam.color_image_output_port().Eval(c)
    cam.depth_image_32F_output_port().Eval(c)


def run_niryo_trial(spec: TrialSpec, model=None, image_out=None, record_html=None,
                    inference: InferenceConfig | None = None, config: TrialConfig | None = None) -> NiryoTrialRecord:
    """One trial of the protocol, judged by the physics; never raises for a stage's failure.
    inference: the runtime of the default model (ignored when `model` is given); config: the
    trials' variation and calibration fallback (DEFAULT_TRIAL)."""
    config = config or DEFAULT_TRIAL
    grconvnet = spec.detector == "grconvnet"
    model = model or (default_model(inference) if grconvnet else None)
    scenario = trial_scenario(spec, config)
    # the cell's set-up, once per process and GDP (cached): not part of the trial's time
    stored = stored_calibration(spec.gdp, scenario) if config.stored_calibration else None
    wall0 = time.perf_counter()
    meshcat = None
    if record_html:
        from pydrake.geometry import Meshcat, MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))
    sys_ = build_niryo_diagram(scenario, spec.gdp, model, spec.approach, meshcat,
                               detector=None if grconvnet else spec.detector, gdp_q=trial_gdp(spec, config),
                               stored_calibration=stored, view=config.view, ranking=config.ranking,
                               grasp_height=config.grasp_height)
    diagram = sys_.diagram
    ctx = diagram.CreateDefaultContext()
    initialize_context(sys_.station, sys_.diff_ik, ctx)
    warm_up_camera(sys_.station, ctx)

    def sub(system):
        return system.GetMyContextFromRoot(ctx)

    # the monitor runs after every step: its ports and contexts are looked up once, and the
    # perception checks stop once perception has passed (their states latch: nothing can change)
    cal_state, cal_ctx = sys_.calibrator.GetOutputPort("state"), sub(sys_.calibrator)
    sel_port, sel_ctx = sys_.selector.GetOutputPort("selection"), sub(sys_.selector)
    out_port, mon_ctx = sys_.monitor.GetOutputPort("outcome"), sub(sys_.monitor)
    phase_port, plan_ctx = sys_.planner.GetOutputPort("phase"), sub(sys_.planner)
    perception_passed = [False]

    def perception_failure():
        if cal_state.Eval(cal_ctx)[0] < 0:
            return "marker_not_found"
        sel = sel_port.Eval(sel_ctx)
        return sel.failure if sel.ran else None

    def monitor_fn(root):
        if not perception_passed[0]:
            if perception_failure():
                return EventStatus.ReachedTermination(diagram, "perception failed")
            sel = sel_port.Eval(sel_ctx)
            perception_passed[0] = bool(sel.ran and sel.failure is None)
        out = out_port.Eval(mon_ctx)
        if out.failure is not None:
            return EventStatus.ReachedTermination(diagram, "failed")
        if int(phase_port.Eval(plan_ctx)[0]) == PickPhase.DONE:
            return EventStatus.ReachedTermination(diagram, "done")
        return EventStatus.Succeeded()

    sim = Simulator(diagram, ctx)
    sim.set_monitor(monitor_fn)
    vis = sys_.station.visualizer
    if vis is not None:
        vis.StartRecording()
    sim.Initialize()
    sim.AdvanceTo(MAX_TRIAL_SIM_S)
    if vis is not None:
        vis.StopRecording()
        vis.PublishRecording()
        Path(record_html).parent.mkdir(parents=True, exist_ok=True)
        Path(record_html).write_text(meshcat.StaticHtml())

    outcome = sys_.monitor.GetOutputPort("outcome").Eval(sub(sys_.monitor))
    phase = PickPhase(int(sys_.planner.GetOutputPort("phase").Eval(sub(sys_.planner))[0]))
    cal = sys_.calibrator.GetOutputPort("status").Eval(sub(sys_.calibrator))
    detection = sub(sys_.detector).get_abstract_state(0).get_value()
    sel = sys_.selector.GetOutputPort("selection").Eval(sub(sys_.selector))
    failure = perception_failure()
    if failure is None and outcome.failure is not None:
        failure = _MONITOR_FAILURES[outcome.failure]
    if failure is None and not outcome.completed:
        failure = "timeout"

    pose_ms = None
    if cal.wall_s and detection.wall_s:
        t0 = time.perf_counter()
        [grasp_pose(g, sys_.camera, cal.X_WC, spec.approach, config.grasp_height) for g in detection.grasps]
        est_ms = (time.perf_counter() - t0) * 1000
        frame = sub(sys_.grabber).get_abstract_state(0).get_value()
        pose_ms = ((frame.capture_ms or 0.0) + (cal.wall_s[1] - cal.wall_s[0]) * 1000
                   + (detection.wall_s[1] - detection.wall_s[0]) * 1000 + est_ms)
    image = None
    if image_out and detection.ran and detection.image is not None:
        import cv2

        chosen = [detection.grasps[sel.rank]] if sel.rank is not None else detection.grasps[:1]
        Path(image_out).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(image_out), draw_grasps(detection.image, chosen))
        image = str(image_out)

    return NiryoTrialRecord(
        key=spec.key, object=spec.object, pose=get_object(spec.object).rest_pose(spec.pose).name, pose_index=spec.pose,
        gdp=spec.gdp, trial=spec.trial, seed=spec.seed, approach=spec.approach,
        success=bool(outcome.success), completed=bool(outcome.completed) and failure is None, failure=failure,
        phase_reached=phase.name.lower(),
        inference_ms=detection.inference_ms, pose_generation_ms=pose_ms, ik_ms=sel.ik_ms if sel.ran else None,
        grasp_rank=sel.rank, grasps_detected=len(detection.grasps), calibration_method=cal.method or None,
        sim_time_s=round(ctx.get_time(), 3), wall_time_s=round(time.perf_counter() - wall0, 3),
        lift_height_m=outcome.lift_height, slip_mm=outcome.slip_mm,
        grasp_xyz=[] if sel.grasp is None else [round(float(v), 4) for v in sel.grasp.X_WG.translation()],
        grasp_axis=[] if sel.grasp is None else [round(float(v), 4) for v in sel.grasp.X_WG.rotation().matrix()[:, 1]],
        grasp_width_m=None if sel.grasp is None else round(float(sel.grasp.width), 4),
        image=image, crop_zoom=None if detection.crop_zoom is None else round(float(detection.crop_zoom), 3),
    )
