"""The shipped GR-ConvNet in the detector and pose-estimator systems, on rendered scenes."""

import json
import subprocess
import sys

import pytest

from drake_grasp.niryo.detector import DEFAULT_WEIGHTS, GraspPoseEstimator, detect, grasp_pose
from drake_grasp.niryo.grconvnet import load_model
from drake_grasp.core.objects import get_object
from drake_grasp.niryo.aruco import calibrate, marker_specs
from drake_grasp.niryo.gdp import capture_at_gdp
from drake_grasp.core.scenario import scenario_for_object


@pytest.fixture(scope="module")
def model():
    return load_model(DEFAULT_WEIGHTS)


def top_grasp_on_object(model, name, pose=0, gdp="perpendicular"):
    s = scenario_for_object(name, pose)
    s.camera.depth_noise = True
    cap = capture_at_gdp(gdp, s)
    cal = calibrate(cap.rgb, cap.depth, cap.camera, marker_specs(s), [*s.workspace.center, 0.0])
    assert cal.found
    det = detect(model, cap.rgb, cap.depth, cal.workspace_center_px)
    assert det.grasps, "no grasp detected"
    G = grasp_pose(det.grasps[0], cap.camera, cal.X_WC)
    # is the grasp centre inside the object (grown by 5 mm), in the object's frame?
    from drake_grasp.core.scenario import resolve_placements
    from pydrake.math import RigidTransform, RollPitchYaw

    placement = resolve_placements(s)[0]
    X_WO = RigidTransform(RollPitchYaw(placement.rpy), placement.xyz)
    p_O = X_WO.inverse() @ G.X_WG.translation()
    return get_object(name).contains(p_O[None], margin=0.005)[0], det, G


def test_detector_top_grasp_lies_on_the_cube(model):
    on, det, G = top_grasp_on_object(model, "cube")
    assert on, G.X_WG.translation()
    assert det.inference_ms > 0
    # top-down view: the approach points down, the opening fits the 5 cm cube
    assert G.X_WG.rotation().matrix()[2, 2] < -0.95
    assert 0.02 < G.width < 0.08


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cylinder", "sphere", "banana", "drill"])
def test_detector_top_grasp_lies_on_each_object(model, name):
    on, _, G = top_grasp_on_object(model, name)
    assert on, G.X_WG.translation()


def test_pose_estimator_keeps_rank_order(model):
    s = scenario_for_object("cube")
    cap = capture_at_gdp("perpendicular", s)
    cal = calibrate(cap.rgb, cap.depth, cap.camera, marker_specs(s), [*s.workspace.center, 0.0])
    det = detect(model, cap.rgb, cap.depth, cal.workspace_center_px)
    est = GraspPoseEstimator(cap.camera)
    ctx = est.CreateDefaultContext()
    est.GetInputPort("grasps").FixValue(ctx, det.grasps)
    est.GetInputPort("X_WC").FixValue(ctx, cal.X_WC)
    poses = est.GetOutputPort("grasp_poses").Eval(ctx)
    assert [p.quality for p in poses] == [g.rect.quality for g in det.grasps]
    assert poses == sorted(poses, key=lambda p: -p.quality)


def test_cli_detect_on_a_capture_bundle(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "drake_grasp.cli.app", *a], capture_output=True, text=True,
                                    timeout=300)
    out = run("capture", "--gdp", "perpendicular", "--out", str(tmp_path / "b"))
    assert out.returncode == 0, out.stderr
    out = run("detect", "--bundle", str(tmp_path / "b"), "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout.strip().splitlines()[-1])
    assert d["grasps"] and d["inference_ms"] > 0
    g = d["grasps"][0]
    for key in ("quality", "center_px", "angle_deg", "width_px", "X_WG"):
        assert key in g
    assert len(g["X_WG"]["xyz"]) == 3 and len(g["X_WG"]["rpy"]) == 3
    assert (tmp_path / "b" / "detections.png").stat().st_size > 1000
    bad = run("detect", "--bundle", str(tmp_path / "b"), "--weights", str(tmp_path / "none.pt"))
    assert bad.returncode == 2 and "no such weights" in bad.stderr


def test_a_protocol_detector_runs_behind_the_same_detection_stage(tmp_path, monkeypatch):
    # DetectionStage serves GR-ConvNet and any niryo.detectors detector: same ports, state, outputs;
    # its campaign does not record GR-ConvNet's decoder ranking (a change of it is not its change)
    # and never loads GR-ConvNet
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.niryo import protocol
    from drake_grasp.niryo.protocol import niryo_specs, run_campaign

    def no_grconvnet(*_, **__):
        raise AssertionError("a geometric campaign loaded GR-ConvNet")

    monkeypatch.setattr(protocol, "default_model", no_grconvnet)

    specs = niryo_specs(["cube"], 1, ["perpendicular"], 1, 0, detector="geometric")
    rec = run_campaign(specs, tmp_path, workers=0, campaign="niryo/geometric", progress=False)[0]
    assert rec["grasps_detected"] > 0 and rec["success"] and rec["completed"]
    st = ResultsStore(tmp_path / "results.sqlite", readonly=True)
    assert "ranking" not in st.config("niryo/geometric")["trial"]
    st.close()
    # a store written when such a campaign still recorded GR-ConvNet's SHA-256 (which it never
    # runs) resumes whatever the shipped weights are now, and drops the key
    import json
    import sqlite3

    db = sqlite3.connect(tmp_path / "results.sqlite")
    with db:
        config = json.loads(db.execute("SELECT config FROM campaigns WHERE campaign = 'niryo/geometric'").fetchone()[0])
        db.execute("UPDATE campaigns SET config = ? WHERE campaign = 'niryo/geometric'",
                   (json.dumps({**config, "grconvnet_sha256": "0123456789abcdef"}),))
    db.close()
    again = run_campaign(specs, tmp_path, workers=0, resume=True, campaign="niryo/geometric", progress=False)[0]
    assert again == rec  # nothing re-run
    st = ResultsStore(tmp_path / "results.sqlite", readonly=True)
    assert "grconvnet_sha256" not in st.config("niryo/geometric")
    st.close()


def test_grconvnet_behind_the_detector_interface_gives_the_stages_grasps(model):
    """niryo.detectors.GRConvNetDetector (what a user wraps) returns what the pipeline's own stage
    computes, surface points included (they decide the vertical grasp's centre)."""
    import numpy as np

    from drake_grasp.niryo.detectors import GRConvNetDetector

    s = scenario_for_object("drill", 1)
    cap = capture_at_gdp("perpendicular", s)
    cal = calibrate(cap.rgb, cap.depth, cap.camera, marker_specs(s), [*s.workspace.center, 0.0])
    stage = detect(model, cap.rgb, cap.depth, cal.workspace_center_px, 5, cap.camera).grasps
    wrapped = GRConvNetDetector(model=model).detect(cap.rgb, cap.depth, cap.camera, cal.workspace_center_px)
    assert wrapped == stage and wrapped
    assert all(a.points_C is not None and np.array_equal(a.points_C, b.points_C) for a, b in zip(wrapped, stage))


def test_the_fitted_view_zooms_out_onto_the_drill_and_the_default_keeps_the_source_crop(model):
    """The drill (about 18 cm) overhangs the source's 224-pixel crop: --view fit zooms out onto it
    and still finds grasps; the default detects in the source's crop."""
    from drake_grasp.niryo.view import FIT_VIEW

    s = scenario_for_object("drill", 1)
    cap = capture_at_gdp("perpendicular", s)
    cal = calibrate(cap.rgb, cap.depth, cap.camera, marker_specs(s), [*s.workspace.center, 0.0])
    default = detect(model, cap.rgb, cap.depth, cal.workspace_center_px, 5, cap.camera)
    fitted = detect(model, cap.rgb, cap.depth, cal.workspace_center_px, 5, cap.camera, FIT_VIEW)
    assert default.crop_zoom == 1.0
    assert 1.0 < fitted.crop_zoom <= FIT_VIEW.max_zoom and fitted.grasps
