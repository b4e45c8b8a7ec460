"""ArUco calibration at the three GDPs, against the simulated truth, with the depth noise on."""

import json
import subprocess
import sys

import numpy as np
import pytest
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_grasp.niryo.aruco import ArucoCalibrator, calibrate, marker_specs
from drake_grasp.niryo.bundle import BundleError, read_bundle, write_bundle
from drake_grasp.niryo.gdp import (
    GDP_NAMES,
    calibrate_gdp,
    calibration_errors,
    capture_at_gdp,
    gdp_positions,
    view_margins,
)
from drake_grasp.core.scenario import MarkerConfig, scenario_for_object


def noisy_scenario(seed=0):
    s = scenario_for_object("cube", seed=seed)
    s.camera.depth_noise = True
    return s


@pytest.mark.parametrize("gdp", GDP_NAMES)
def test_gdp_sees_the_workspace_and_a_marker(gdp):
    m = view_margins(gdp_positions(gdp), noisy_scenario())
    assert m["workspace"] > 10 and max(m["markers"].values()) > 10
    if gdp != "perpendicular":
        assert m["tilt_deg"] >= 25.0
    else:
        assert m["tilt_deg"] < 1.0


@pytest.mark.parametrize("gdp", GDP_NAMES)
def test_extrinsics_within_bounds_at_each_gdp(gdp):
    capture, result, err = calibrate_gdp(gdp, noisy_scenario())
    assert result.found and result.method == "corners+depth", result.reason
    assert err["translation_error_mm"] <= 5.0
    assert err["rotation_error_deg"] <= 1.5
    assert err["centre_error_px"] <= 3.0


@pytest.mark.parametrize("gdp", GDP_NAMES)
def test_any_visible_marker_of_the_ring_calibrates(gdp):
    """The ring (four plates): each GDP sees two, and each of them alone calibrates within bounds
    (an object may hide the other)."""
    s = noisy_scenario()
    capture = capture_at_gdp(gdp, s)
    ws = np.array([*s.workspace.center, 0.0])
    specs = marker_specs(s)
    full = calibrate(capture.rgb, capture.depth, capture.camera, specs, ws)
    assert len(full.marker_ids) >= 2, full.marker_ids
    for i in full.marker_ids:
        r = calibrate(capture.rgb, capture.depth, capture.camera, [m for m in specs if m.id == i], ws)
        err = calibration_errors(r, capture, ws)
        assert r.found and r.marker_ids == [i]
        assert err["translation_error_mm"] <= 5.0 and err["rotation_error_deg"] <= 1.5, (i, err)


def test_marker_out_of_view_is_a_status():
    s = noisy_scenario()
    capture = capture_at_gdp([2.5, 0.0, 0.0, 0.0, -1.57, 0.0], s)  # looking at the table behind the robot
    result = calibrate(capture.rgb, capture.depth, capture.camera, marker_specs(s), np.zeros(3))
    assert not result.found and "no ArUco marker" in result.reason
    assert calibration_errors(result, capture, np.zeros(3))["translation_error_mm"] is None


def test_occluded_markers_are_a_status():
    s = noisy_scenario()
    # every plate below the table top: the table hides them from the camera
    s.markers = [MarkerConfig(m.id, [m.xyz[0], m.xyz[1], -0.02]) for m in s.markers]
    capture, result, _ = calibrate_gdp("perpendicular", s)
    assert not result.found and result.X_WC is None


def test_calibrator_system_with_fixed_images():
    s = noisy_scenario()
    capture = capture_at_gdp("perpendicular", s)
    cal = ArucoCalibrator(capture.camera, marker_specs(s), [*s.workspace.center, 0.0])
    ctx = cal.CreateDefaultContext()
    rgba = ImageRgba8U(capture.camera.width, capture.camera.height)
    rgba.mutable_data[:, :, :3] = capture.rgb
    rgba.mutable_data[:, :, 3] = 255
    depth = ImageDepth32F(capture.camera.width, capture.camera.height)
    depth.mutable_data[:, :, 0] = capture.depth
    cal.GetInputPort("rgb_image").FixValue(ctx, rgba)
    cal.GetInputPort("depth_image").FixValue(ctx, depth)
    assert not cal.GetOutputPort("status").Eval(ctx).found  # nothing until it calibrates
    result = cal.calibrate_now(ctx)
    assert result.found
    X = cal.GetOutputPort("X_WC").Eval(ctx)
    assert np.linalg.norm(X.translation() - capture.X_WC_true.translation()) < 0.005
    px = cal.GetOutputPort("workspace_center_px").Eval(ctx)
    assert np.all(np.isfinite(px))


def test_bundle_round_trip_and_bad_bundle(tmp_path):
    s = noisy_scenario()
    capture = capture_at_gdp("perpendicular", s)
    markers = marker_specs(s)
    ws = np.array([*s.workspace.center, 0.0])
    result = calibrate(capture.rgb, capture.depth, capture.camera, markers, ws)
    out = write_bundle(tmp_path / "b", capture.rgb, capture.depth, capture.camera, result, markers, ws, 0.15,
                       capture.X_WC_true)
    b = read_bundle(out)
    np.testing.assert_array_equal(b.rgb, capture.rgb)
    np.testing.assert_array_equal(b.depth, capture.depth)
    assert b.camera == capture.camera and b.calibration["found"]
    np.testing.assert_allclose(b.X_WC.GetAsMatrix4(), result.X_WC.GetAsMatrix4())
    (out / "camera.json").write_text("{}")
    with pytest.raises(BundleError, match="camera.json"):
        read_bundle(out)
    with pytest.raises(BundleError, match="not a bundle"):
        read_bundle(tmp_path / "nothing")


def test_cli_calibrate_json():
    out = subprocess.run([sys.executable, "-m", "drake_grasp.cli.app", "calibrate", "--gdp", "left", "--json"],
                         capture_output=True, text=True, timeout=300, check=True)
    d = json.loads(out.stdout.strip().splitlines()[-1])
    assert d["gdp"] == "left" and d["found"]
    for key in ("translation_error_mm", "rotation_error_deg", "centre_error_px"):
        assert d[key] is not None
    assert d["translation_error_mm"] <= 5.0 and d["rotation_error_deg"] <= 1.5
