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
