"""The fast paths give the old paths' results: GR-ConvNet's ONNX graph (niryo/runtime.py) against
the torch module on rendered images, the culled dataset labelling against core.antipodal's."""

import numpy as np
import pytest
import torch

from drake_grasp.niryo.grconvnet import GRConvNet, GRConvNetConfig, load_model
from drake_grasp.niryo.runtime import ConvGRConvNet, InferenceConfig, onnx_available, runtime_model

MAP_TOLERANCE = 1e-4  # measured max |ONNX - torch| over the four maps: ~1e-6


def _scenes(n=6, seed=11):
    from drake_grasp.niryo import dataset as D

    D._worker_init()
    r = D._WORKER["renderer"]
    out = []
    for i in range(n):
        rng, _unseen, placed, X_WC, _tilt = D._scene(r, seed, i, 0.15)
        rgb, depth = r.render(placed, X_WC, rng, noise=True)
        centre = r.camera.project(X_WC.inverse() @ np.array([*r.scenario.workspace.center, 0.0]))
        out.append((rgb, depth, centre, placed, X_WC, r.camera))
    return D, out


@pytest.fixture(scope="module")
def scenes():
    return _scenes()


def test_conv_graph_equals_the_module_on_random_weights():
    torch.manual_seed(0)
    net = GRConvNet(GRConvNetConfig(channels=8)).eval()
    for m in net.modules():  # non-trivial BatchNorm statistics
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    x = torch.randn(1, 4, 224, 224)
    with torch.no_grad():
        want = torch.cat(net(x), 1)
        got = ConvGRConvNet(net)(x)
    assert got.shape == want.shape
    assert float((got - want).abs().max()) < MAP_TOLERANCE


@pytest.mark.skipif(not onnx_available(), reason="onnxruntime not installed")
def test_onnx_runtime_gives_the_same_top_grasps_on_rendered_images(scenes):
    from drake_grasp.niryo.detector import detect

    _D, frames = scenes
    net = load_model_default()
    fast = runtime_model(net, InferenceConfig(runtime="onnx", threads=1))
    same = 0
    for rgb, depth, centre, *_ in frames:
        a = detect(net, rgb, depth, centre)
        b = detect(fast, rgb, depth, centre)
        ta = [(g.rect.x, g.rect.y) for g in a.grasps[:1]]
        tb = [(g.rect.x, g.rect.y) for g in b.grasps[:1]]
        same += ta == tb
        if a.grasps and b.grasps:
            assert abs(a.grasps[0].rect.angle - b.grasps[0].rect.angle) < 1e-3
            assert abs(a.grasps[0].rect.width - b.grasps[0].rect.width) < 1e-2
    assert same == len(frames)


@pytest.mark.skipif(not onnx_available(), reason="onnxruntime not installed")
def test_onnx_maps_within_bound(scenes):
    from drake_grasp.niryo.preprocess import crop_transform, network_input

    _D, frames = scenes
    net = load_model_default()
    fast = runtime_model(net, InferenceConfig(runtime="onnx"))
    for rgb, depth, centre, *_ in frames[:2]:
        x = torch.from_numpy(network_input(rgb, depth, crop_transform(centre, 224), net.config))[None]
        with torch.no_grad():
            want = torch.cat(net(x), 1).numpy()
        got = np.concatenate(fast(x), 1)
        assert np.abs(got - want).max() < MAP_TOLERANCE


def test_torch_runtime_is_the_module_itself():
    net = load_model_default()
    assert runtime_model(net, InferenceConfig(runtime="torch")) is net
    with pytest.raises(ValueError, match="runtime"):
        InferenceConfig(runtime="tensorrt")


def test_culled_labelling_gives_the_same_rectangles(scenes):
    D, frames = scenes
    for _rgb, depth, _c, placed, X_WC, camera in frames:
        old = D.rectangles_for_scene(placed, D._grasps_O, X_WC, camera, depth, np.random.default_rng(1), culled=False)
        new = D.rectangles_for_scene(placed, D._grasps_O, X_WC, camera, depth, np.random.default_rng(1), culled=True)
        assert [r.as_dict() for r in new] == [r.as_dict() for r in old]


def test_generated_label_files_match_the_old_path_byte_for_byte(tmp_path, monkeypatch):
    from drake_grasp.niryo import dataset as D

    new_dir, old_dir = tmp_path / "new", tmp_path / "old"
    D.generate(new_dir, 3, seed=5, workers=1, progress=False)
    orig = D.rectangles_for_scene
    monkeypatch.setattr(D, "rectangles_for_scene", lambda *a, **k: orig(*a, **{**k, "culled": False}))
    D.generate(old_dir, 3, seed=5, workers=1, progress=False)
    for i in range(3):
        for suffix in ("cpos.txt", "cneg.txt", "camera.json"):
            assert D.sample_path(new_dir, i, suffix).read_bytes() == D.sample_path(old_dir, i, suffix).read_bytes()


def load_model_default():
    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS

    return load_model(DEFAULT_WEIGHTS)


def _old_mask(corners, shape):
    import cv2

    mask = np.zeros(shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(corners).astype(np.int32), 1)
    return mask


def test_polygon_windows_hold_the_full_image_masks_pixels(scenes):
    """grasp_depths, surface_points and the calibration's marker masks work in a window around the
    polygon (core.camera.polygon_window): the same pixels, in the same order, as the full-image
    masks they replaced, for rectangles anywhere, across the image's edges too."""
    import cv2

    from drake_grasp.core.camera import polygon_window, valid_depth
    from drake_grasp.niryo.detector import grasp_depths, surface_points
    from drake_grasp.niryo.rectangles import GraspRectangle

    _D, sc = scenes
    rng = np.random.default_rng(5)
    depth = np.asarray(sc[0][1], dtype=np.float32)
    cam = sc[0][5]
    h, w = depth.shape
    for _ in range(300):
        r = GraspRectangle(rng.uniform(-20, w + 20), rng.uniform(-20, h + 20), rng.uniform(-np.pi, np.pi),
                           rng.uniform(2, 120), rng.uniform(2, 60))
        full = _old_mask(r.corners(), depth.shape)
        mask, win = polygon_window(r.corners(), depth.shape)
        got = np.zeros(depth.shape, np.uint8)
        if mask is not None:
            got[win] = mask
        assert np.array_equal(got, full)
        # erosion in a window padded by 3 = erosion over the whole image (the marker masks)
        mask3, win3 = polygon_window(r.corners(), depth.shape, pad=3)
        got3 = np.zeros(depth.shape, np.uint8)
        if mask3 is not None:
            got3[win3] = cv2.erode(mask3, np.ones((5, 5), np.uint8))
        assert np.array_equal(got3, cv2.erode(full, np.ones((5, 5), np.uint8)))
        # the detector's helpers against their full-image forms
        g = GraspRectangle(r.x, r.y, r.angle, r.width * 1.2, max(r.jaw * 1.2, 6.0))
        vals = depth[(_old_mask(g.corners(), depth.shape) > 0) & valid_depth(depth)]
        old = None if vals.size == 0 else (float(np.min(vals)), float(np.percentile(vals, 95)))
        assert grasp_depths(r, depth) == old
        pts, _centre = surface_points(r, depth, cam, 0.4)
        from drake_grasp.niryo.detector import JAW_HALF_WINDOW, POINTS_GROW

        jaw = max(r.jaw * POINTS_GROW[1], 5 * JAW_HALF_WINDOW * cam.fx / 0.4)
        sp = GraspRectangle(r.x, r.y, r.angle, r.width * POINTS_GROW[0], jaw)
        v, u = np.nonzero((_old_mask(sp.corners(), depth.shape) > 0) & valid_depth(depth))
        if u.size == 0:
            assert pts is None
        else:
            assert np.array_equal(pts, cam.deproject(np.stack([u, v], axis=1).astype(float), depth[v, u]))


def test_batched_exit_hits_give_the_per_ray_loop_s_grasps_bit_for_bit():
    """sample_antipodal tests each ray's exit hits for all rays at once (core.antipodal._exit_faces);
    the per-ray loop it replaced is benchmarks/antipodal_speed.py's baseline. On objects whose
    primitives overlap (a hit buried in another primitive is skipped for the next) both give the
    same grasps to the bit: every label and hold-table name depends on them."""
    import importlib.util
    import zlib
    from pathlib import Path
    from unittest import mock

    from drake_grasp.core import antipodal
    from drake_grasp.core.scene import pool_entries

    spec = importlib.util.spec_from_file_location(
        "antipodal_speed", Path(__file__).parents[1] / "benchmarks" / "antipodal_speed.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    batched = antipodal._exit_faces
    skipped = []

    def counting(model, pts, dirs, t, order, prim, tries=4):
        out = batched(model, pts, dirs, t, order, prim, tries)
        skipped.append(int(((out >= 0) & (out != order[:, 0])).sum()))  # rays whose nearest exit was buried
        return out

    for key, model in pool_entries(["drill@1", "l_block_00", "dumbbell_01"]).items():
        rng = lambda: np.random.default_rng(zlib.crc32(key.encode()))  # noqa: E731
        with mock.patch.object(antipodal, "_exit_faces", counting):
            new = antipodal.sample_antipodal(model, 600, rng())
        with mock.patch.object(antipodal, "_exit_faces", bench._per_ray):
            old = antipodal.sample_antipodal(model, 600, rng())
        assert len(new) > 100
        for f in ("center", "axis", "width"):
            assert np.array_equal(getattr(old, f), getattr(new, f)), (key, f)
    assert min(skipped) > 0, skipped  # each object had rays whose first exit hit was skipped
