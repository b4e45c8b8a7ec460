"""Issue 33: trials that vary (object re-placement, arm repeatability), calibration that survives
hidden markers (the GDP's stored calibration), and the vertical approach from a tilted view."""

import json
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from drake_grasp.core.camera import CameraModel
from drake_grasp.core.scenario import MarkerConfig, scenario_for_object
from drake_grasp.niryo.aruco import ArucoCalibrator, marker_specs
from drake_grasp.niryo.detector import DetectedGrasp, grasp_pose
from drake_grasp.niryo.gdp import camera_pose_at, capture_at_gdp, gdp_positions, perturbed_gdp, stored_calibration
from drake_grasp.niryo.protocol import niryo_specs, trial_seed
from drake_grasp.niryo.rectangles import GraspRectangle
from drake_grasp.niryo.trial import DEFAULT_TRIAL, TrialConfig, TrialVariation, trial_gdp, trial_scenario, TrialSpec


def test_trials_of_a_scene_are_re_placed_within_the_stated_spread():
    v = DEFAULT_TRIAL.variation
    assert (v.placement_m, v.placement_deg, v.arm_repeatability_m) == (0.01, 10.0, 0.0005)
    specs = niryo_specs(["cube"], 1, ["left"], 7, seed=0)
    xs, yaws = [], []
    for s in specs:
        o = trial_scenario(s).objects[0]
        xs.append(o.xy)
        yaws.append(o.yaw_deg)
    xs, yaws = np.array(xs), np.array(yaws)
    assert np.all(np.abs(xs - [0.26, 0.0]) <= 0.01 + 1e-12) and np.all(np.abs(yaws) <= 10.0)
    assert np.ptp(xs[:, 0]) > 0.005 and np.ptp(yaws) > 5.0  # the trials differ by more than a few mm
    # the same trial gives the same placement; no variation gives the catalogue pose
    assert trial_scenario(specs[3]).objects[0].xy == trial_scenario(specs[3]).objects[0].xy
    still = TrialConfig(TrialVariation(0.0, 0.0, 0.0))
    assert trial_scenario(specs[3], still).objects[0].xy == [0.26, 0.0]
    np.testing.assert_array_equal(trial_gdp(specs[3], still), gdp_positions("left"))


@pytest.mark.parametrize("gdp", ["perpendicular", "left"])
def test_arm_repeatability_moves_the_camera_within_its_bound(gdp):
    q = gdp_positions(gdp)
    p0 = camera_pose_at(q).translation()
    moves = []
    for k in range(20):
        qk = perturbed_gdp(q, 0.0005, np.random.default_rng(k))
        moves.append(np.linalg.norm(camera_pose_at(qk).translation() - p0))
        assert np.max(np.abs(qk - q)) < 0.01  # a joint-space error of milliradians
    assert max(moves) <= 0.0005 * 1.05 and max(moves) > 0.0002
    spec = TrialSpec("cube", 0, gdp, 2, trial_seed(0, f"cube/0/{gdp}/2"))
    np.testing.assert_array_equal(trial_gdp(spec), trial_gdp(spec))


def test_trial_config_is_recorded_in_the_campaign_config():
    d = TrialConfig().as_config()
    assert d == {"variation": {"placement_m": 0.01, "placement_deg": 10.0, "arm_repeatability_m": 0.0005},
                 "stored_calibration": True, "ranking": "quality_x_angle_certainty", "grasp_height": "widest"}
    with pytest.raises(ValueError, match="ranking must be one of"):
        TrialConfig(ranking="q")
    with pytest.raises(ValueError, match="grasp_height must be one of"):
        TrialConfig(grasp_height="deep")
    assert "grasp_height" not in TrialConfig().as_config(grconvnet=False)


def test_a_stored_trial_config_reads_back_and_one_stored_before_the_ranking_ranked_by_quality_from_the_top():
    import dataclasses

    from drake_grasp.niryo.report_page import _command
    from drake_grasp.niryo.view import FIT_VIEW

    for t in (DEFAULT_TRIAL, dataclasses.replace(DEFAULT_TRIAL, view=FIT_VIEW, ranking="quality", stored_calibration=False,
                                                 grasp_height="top"),
              TrialConfig(TrialVariation(0.0, 5.0, 0.0))):
        assert TrialConfig.from_config(json.loads(json.dumps(t.as_config()))) == t
    old = {"variation": {"placement_m": 0.01, "placement_deg": 10.0, "arm_repeatability_m": 0.0005},
           "stored_calibration": True}  # results/niryo's config before 2026-12-25
    assert TrialConfig.from_config(old) == dataclasses.replace(DEFAULT_TRIAL, ranking="quality", grasp_height="top")
    assert _command({"seed": 0, "trial": old}, "runs/x").endswith(
        "--seed 0 --ranking quality --grasp-height top --out runs/x")
    cmd = _command({"seed": 0, "trial": DEFAULT_TRIAL.as_config()}, "runs/x")
    assert "--ranking" not in cmd and "--grasp-height" not in cmd


def test_hidden_markers_fall_back_to_the_stored_calibration():
    s = scenario_for_object("cube", seed=0)
    s.camera.depth_noise = True
    stored = stored_calibration("left", s)
    assert stored.found and stored.method == "corners+depth"
    assert stored_calibration("left", s) is stored  # taken once per process
    # every plate below the table top: the camera sees none
    hidden = scenario_for_object("cube", seed=0)
    hidden.camera.depth_noise = True
    hidden.markers = [MarkerConfig(m.id, [m.xyz[0], m.xyz[1], -0.02]) for m in s.markers]
    cap = capture_at_gdp("left", hidden)
    ws = [*s.workspace.center, 0.0]
    for with_stored in (False, True):
        cal = ArucoCalibrator(cap.camera, marker_specs(s), ws, stored=stored if with_stored else None)
        ctx = cal.CreateDefaultContext()
        from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

        rgba = ImageRgba8U(cap.camera.width, cap.camera.height)
        rgba.mutable_data[:, :, :3] = cap.rgb
        depth = ImageDepth32F(cap.camera.width, cap.camera.height)
        depth.mutable_data[:, :, 0] = cap.depth
        cal.GetInputPort("rgb_image").FixValue(ctx, rgba)
        cal.GetInputPort("depth_image").FixValue(ctx, depth)
        r = cal.calibrate_now(ctx)
        if not with_stored:
            assert not r.found
            continue
        assert r.found and r.method == "stored" and "hidden" in r.reason
        err = np.linalg.norm(r.X_WC.translation() - cap.X_WC_true.translation())
        assert err < 0.005
        assert np.linalg.norm(r.workspace_center_px - cap.camera.project(cap.X_WC_true.inverse() @ np.array(ws))) < 3.0


def _tilted_box_view(tilt_deg=29.0, size=0.05, centre=(0.26, 0.0)):
    """Depth rendered analytically: a camera 0.4 m from a box (size^3 on the table at z = 0), tilted
    about world x; returns camera, X_WC and the depth image."""
    cam = CameraModel(640, 480, 615.0, 615.0, 319.5, 239.5)
    t = math.radians(tilt_deg)
    c = np.array([centre[0], centre[1], size / 2])
    R = RollPitchYaw(math.pi + t, 0, -math.pi / 2).ToRotationMatrix()  # optical axis down, tilted
    z_C = R.matrix()[:, 2]
    X_WC = RigidTransform(R, c - 0.4 * z_C)
    v, u = np.mgrid[0:480, 0:640]
    rays_C = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, float)], -1)
    rays_W = rays_C @ R.matrix().T
    o = X_WC.translation()
    lo = np.array([centre[0] - size / 2, centre[1] - size / 2, 0.0])
    hi = np.array([centre[0] + size / 2, centre[1] + size / 2, size])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / rays_W, (hi - o) / rays_W
    tn, tf = np.nanmax(np.minimum(t1, t2), -1), np.nanmin(np.maximum(t1, t2), -1)
    t_table = -o[2] / rays_W[..., 2]
    t_hit = np.where((tn <= tf) & (tn > 0), tn, t_table)
    return cam, X_WC, (t_hit * 1.0).astype(np.float32)  # rays_C has z = 1: t is the depth


def test_vertical_grasp_from_a_tilted_view_is_over_the_object_at_the_right_height():
    from drake_grasp.niryo.detector import grasp_depths, surface_points

    cam, X_WC, depth = _tilted_box_view()
    centre_px = cam.project(X_WC.inverse() @ np.array([0.26, 0.0, 0.05]))
    # a rectangle on the box's top, off centre by a third of the box towards its near side
    rect = GraspRectangle(float(centre_px[0]), float(centre_px[1]) + 25.0, 0.0, 120.0, 30.0)
    g = DetectedGrasp(rect, *grasp_depths(rect, depth), *surface_points(rect, depth, cam, grasp_depths(rect, depth)[0]))
    old = grasp_pose(DetectedGrasp(rect, g.depth_near, g.depth_far), cam, X_WC, "vertical").X_WG.translation()
    new = grasp_pose(g, cam, X_WC, "vertical").X_WG.translation()
    # the centre ray at the nearest depth overestimates the top and lands beside the box's middle
    assert np.linalg.norm(new[:2] - [0.26, 0.0]) < 0.004 < np.linalg.norm(old[:2] - [0.26, 0.0])
    assert new[2] == pytest.approx(0.05 - 0.015, abs=0.002)
