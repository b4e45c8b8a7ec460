"""Camera model: project/deproject round trip, invalid depth, and the depth noise model."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from drake_grasp.core.camera import CameraModel, DepthNoise, DepthNoiseModel, InvalidDepthError
from drake_grasp.core.scenario import CameraConfig

CAM = CameraModel.from_config(CameraConfig())


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 639), st.floats(0, 479), st.floats(0.05, 5.0))
def test_deproject_then_project_is_identity(u, v, z):
    p = CAM.deproject([u, v], z)
    assert p[2] == pytest.approx(z)
    np.testing.assert_allclose(CAM.project(p), [u, v], atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.05, 5.0))
def test_project_then_deproject_is_identity(x, y, z):
    uv = CAM.project([x, y, z])
    np.testing.assert_allclose(CAM.deproject(uv, z), [x, y, z], atol=1e-9)


def test_principal_point_deprojects_on_the_optical_axis():
    np.testing.assert_allclose(CAM.deproject([CAM.cx, CAM.cy], 0.4), [0, 0, 0.4])


@pytest.mark.parametrize("bad", [0.0, -0.1, np.nan, np.inf])
def test_invalid_depth_raises_naming_the_pixel(bad):
    with pytest.raises(InvalidDepthError, match=r"pixel \(10.0, 20.0\)"):
        CAM.deproject([10, 20], bad)


def test_invalid_depth_can_be_masked():
    pts = CAM.deproject([[1, 1], [2, 2], [3, 3], [4, 4]], [0.5, 0.0, np.nan, np.inf], invalid="nan")
    assert np.all(np.isfinite(pts[0])) and np.all(np.isnan(pts[1:]))
    depth = np.full((CAM.height, CAM.width), 0.4, np.float32)
    depth[0, 0], depth[1, 1], depth[2, 2] = 0.0, np.nan, np.inf
    P, ok = CAM.depth_to_points(depth)
    assert ok.sum() == depth.size - 3 and np.isnan(P[1, 1]).all()


def test_project_rejects_points_behind_the_camera():
    with pytest.raises(ValueError, match="in front"):
        CAM.project([0, 0, -0.1])


def test_noise_grows_with_distance_and_drops_edge_pixels():
    rng = np.random.default_rng(0)
    model = DepthNoiseModel()
    near = np.full((200, 200), 0.3, np.float32)
    far = np.full((200, 200), 1.5, np.float32)
    s_near = np.std(model.apply(near, rng)[near > 0] - 0.3)
    s_far = np.std(model.apply(far, rng)[far > 0] - 1.5)
    assert s_far > 5 * s_near > 0
    step = np.full((100, 100), 0.4, np.float32)
    step[:, 50:] = 0.5  # a 10 cm depth edge
    noisy = model.apply(step, rng)
    edge_missing = np.mean(noisy[:, 49:51] == 0)
    flat_missing = np.mean(noisy[:, :40] == 0)
    assert edge_missing > 0.3 and flat_missing < 0.01
    # zero-mean: the noise does not bias a plane
    n = model.apply(far, rng)
    assert abs(np.mean(n[n > 0]) - 1.5) < 5e-4


def test_depth_noise_system_is_seeded_by_time():
    from pydrake.systems.sensors import ImageDepth32F

    sys_ = DepthNoise(64, 48, seed=7)
    ctx = sys_.CreateDefaultContext()
    img = ImageDepth32F(64, 48)
    img.mutable_data[:] = 0.5
    sys_.get_input_port().FixValue(ctx, img)
    a = np.array(sys_.get_output_port().Eval(ctx).data)
    b = np.array(sys_.get_output_port().Eval(ctx).data)
    ctx.SetTime(0.1)
    c = np.array(sys_.get_output_port().Eval(ctx).data)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and np.abs(a[a > 0] - 0.5).max() < 0.01


def test_frame_grabber_captures_once_and_holds():
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

    from drake_grasp.core.camera import FrameGrabber

    g = FrameGrabber(8, 6)
    ctx = g.CreateDefaultContext()
    rgb, depth = ImageRgba8U(8, 6), ImageDepth32F(8, 6)
    rgb.mutable_data[:] = 10
    depth.mutable_data[:] = 0.5
    g.GetInputPort("rgb_image").FixValue(ctx, rgb)
    g.GetInputPort("depth_image").FixValue(ctx, depth)
    g.GetInputPort("trigger").FixValue(ctx, [0.0])
    sim = Simulator(g, ctx)
    sim.AdvanceTo(0.05)
    assert g.GetOutputPort("state").Eval(ctx)[0] == 0.0
    g.GetInputPort("trigger").FixValue(ctx, [1.0])
    sim.AdvanceTo(0.1)
    assert g.GetOutputPort("state").Eval(ctx)[0] == 1.0
    rgb.mutable_data[:] = 99  # the camera moves on; the held frame does not
    g.GetInputPort("rgb_image").FixValue(ctx, rgb)
    sim.AdvanceTo(0.2)
    assert np.all(np.asarray(g.GetOutputPort("rgb_image").Eval(ctx).data) == 10)
    assert np.all(np.asarray(g.GetOutputPort("depth_image").Eval(ctx).data) == 0.5)
