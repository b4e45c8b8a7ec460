"""Visuomotor ground truth, data labels, the cost network and the GPD-style detector (no physics)."""

import math

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_grasp.visuomotor.cost import (
    ALONG_WEIGHT,
    ANGLE_WEIGHT,
    NO_GRASP_COST,
    compose,
    cost_to_go,
    hand_distance,
    hand_pose_of,
    relative,
    true_grasps,
    wrap_half_turn,
)
from drake_grasp.visuomotor.costtogo import CostToGoConfig, CostToGoNet, load_model, offset_features, save_model
from drake_grasp.core.errors import WeightsError
from drake_grasp.core.objects import get_object


def test_distance_cases():
    g = np.array([[0.0, 0.0, 0.0]])  # closing axis along world x
    # along the closing axis an error counts ALONG_WEIGHT (0.5), across it fully
    assert hand_distance([[0.01, 0.0, 0.0]], g)[0, 0] == pytest.approx(0.005)
    assert hand_distance([[0.0, -0.01, 0.0]], g)[0, 0] == pytest.approx(0.01)
    assert hand_distance([[0.03, 0.04, 0.0]], g)[0, 0] == pytest.approx(0.04 + ALONG_WEIGHT * 0.03)
    # measured in the grasp's axes, whatever the hand's yaw: turned a quarter, x is across
    g90 = np.array([[0.0, 0.0, math.pi / 2]])
    assert hand_distance([[0.01, 0.0, math.pi / 2]], g90)[0, 0] == pytest.approx(0.01)
    assert hand_distance([[0.01, 0.0, 0.0]], g90)[0, 0] == pytest.approx(0.01 + ANGLE_WEIGHT * math.pi / 2)
    assert hand_distance([[0.0, 0.01, -math.pi / 2]], g90)[0, 0] == pytest.approx(0.005)
    # a parallel-jaw grasp turned half a turn is the same grasp
    assert hand_distance([[0.0, 0.0, math.pi]], g)[0, 0] == pytest.approx(0.0, abs=1e-12)
    # the largest angular difference is a quarter turn
    assert hand_distance([[0.0, 0.0, math.pi / 2]], g)[0, 0] == pytest.approx(ANGLE_WEIGHT * math.pi / 2)
    assert hand_distance([[0.0, 0.0, -0.1]], [[0.0, 0.0, math.pi - 0.1]])[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert hand_distance([[0.0, 0.0, 0.2]], g)[0, 0] == pytest.approx(ANGLE_WEIGHT * 0.2)
    # closest of several; none at all -> the documented large cost
    assert cost_to_go([[0.0, 0.0, 0.0]], np.array([[0.0, 0.1, 0], [0.02, 0, 0]]))[0] == pytest.approx(0.01)
    assert cost_to_go([[0.0, 0.0, 0.0]], np.zeros((0, 3)))[0] == NO_GRASP_COST


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-3.1, 3.1),
       st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-1.5, 1.5))
def test_compose_and_relative_are_inverse(x, y, th, ox, oy, oth):
    hand = np.array([x, y, th])
    p = compose(hand, [[ox, oy, oth]])
    back = relative(hand, p)[0]
    assert np.allclose(back, [ox, oy, oth], atol=1e-9)
    # an offset's length in the hand frame is its length in the world
    assert math.hypot(*(p[0, :2] - hand[:2])) == pytest.approx(math.hypot(ox, oy), abs=1e-12)


def test_offsets_follow_the_hand_axes():
    """Offset y runs along the closing axis, whose yaw is θ; hand_pose_of reads θ back."""
    from drake_grasp.visuomotor.dataset import hand_rotation

    th = 0.7
    R = hand_rotation(th).matrix()
    assert np.allclose(R[:, 2], [0, 0, -1])
    p = compose([0.0, 0.0, th], [[0.0, 0.02, 0.0], [0.02, 0.0, 0.0]])
    assert np.allclose(p[0, :2], 0.02 * R[:2, 1])
    assert np.allclose(p[1, :2], 0.02 * R[:2, 0])
    assert hand_pose_of(R, np.zeros(3))[2] == pytest.approx(th)


def test_true_grasps_of_a_cube_straddle_it():
    from drake_grasp.core.scene import resting_pose

    cube = get_object("cube")
    X = resting_pose(cube, (0, 0, 0), 0.3, (0.47, 0.13))
    g = true_grasps([(cube, X)])
    assert len(g) > 10
    assert np.all(np.hypot(g.poses[:, 0] - 0.47, g.poses[:, 1] - 0.13) < 0.03)
    # the closing axis is across a pair of faces: yaw 0.3 or 0.3 + 90 degrees (mod 180)
    d = np.minimum(np.abs(wrap_half_turn(g.poses[:, 2] - 0.3)), np.abs(wrap_half_turn(g.poses[:, 2] - 0.3 - math.pi / 2)))
    assert np.all(d < math.radians(16))
    assert np.all(g.z <= 0.05)


def _distance_by_hand(p, th, g) -> float:
    """The documented distance, one pair at a time: across and along the grasp's closing axis, and
    the yaw difference modulo half a turn."""
    a = np.array([math.cos(g[2]), math.sin(g[2])])
    e = p - g[:2]
    along, across = e @ a, a[0] * e[1] - a[1] * e[0]
    return abs(across) + ALONG_WEIGHT * abs(along) + ANGLE_WEIGHT * abs((th - g[2] + math.pi / 2) % math.pi - math.pi / 2)


def test_dataset_labels_match_brute_force():
    from drake_grasp.visuomotor import dataset as vd
    from drake_grasp.core.scene import Placed, SceneRenderer, resting_pose
    from drake_grasp.visuomotor.station import visuomotor_scenario

    cube, cyl = get_object("cube"), get_object("cylinder")
    placed = [Placed(cube, "cube", resting_pose(cube, (0, 0, 0), 0.2, (0.45, 0.12))),
              Placed(cyl, "cylinder", resting_pose(cyl, (0, 0, 0), 0.0, (0.52, 0.15)))]
    r = SceneRenderer({"cube": cube, "cylinder": cyl}, visuomotor_scenario())
    grasps = true_grasps([(p.model, p.X_WO) for p in placed])
    data = vd.scene_images(np.random.default_rng(3), placed, r, grasps, 4)
    assert data["depth"].shape == (4, 64, 64)
    for hand, offs, costs in zip(data["hand"], data["offsets"], data["cost"]):
        for o, c in zip(offs, costs):
            # the pose the offset leads to, by hand: x along the hand's x axis (y x z), y along y
            th = hand[2]
            x_axis = np.array([-math.sin(th), math.cos(th)])
            y_axis = np.array([math.cos(th), math.sin(th)])
            p = hand[:2] + o[0] * x_axis + o[1] * y_axis
            best = min(_distance_by_hand(p, th + o[2], g) for g in grasps.poses)
            assert c == pytest.approx(best, abs=1e-5)
    # half the offsets are drawn near true grasps: their costs are small
    assert np.median(data["cost"][:, 5:]) < 0.02
    # the camera sees the objects: the nearest surface is between 12 and 42 cm (+ noise)
    d = data["depth"].astype(float)
    near = np.array([np.min(x[x > 0]) for x in d])
    assert np.all((near > 0.10) & (near < 0.45))


def test_network_batches_offsets_per_image():
    net = CostToGoNet().eval()
    depth = np.random.default_rng(0).uniform(0.2, 0.4, (64, 64)).astype(np.float32)
    offs = np.random.default_rng(1).uniform(-0.05, 0.05, (7, 3))
    batched = net.predict(depth, offs)
    one_by_one = np.array([net.predict(depth, o[None])[0] for o in offs])
    assert batched.shape == (7,)
    assert np.allclose(batched, one_by_one, atol=1e-6)
    # the image part computed once serves every later batch of offsets of that image
    for symmetric in (False, True):
        f = net.predictor(depth, symmetric)
        assert np.allclose(np.concatenate([f(offs[:3]), f(offs[3:])]), net.predict(depth, offs, symmetric), atol=1e-6)
    # two convolutions and two fully connected layers
    assert sum(isinstance(m, torch.nn.Conv2d) for m in net.modules()) == 2
    assert sum(isinstance(m, torch.nn.Linear) for m in net.modules()) == 3  # fc1 split in image/offset parts + fc2


def test_ensemble_combines_networks_by_mean_or_max():
    from drake_grasp.visuomotor.costtogo import CostToGoEnsemble

    torch.manual_seed(0)
    a, b = CostToGoNet().eval(), CostToGoNet().eval()
    depth = np.random.default_rng(0).uniform(0.2, 0.4, (64, 64)).astype(np.float32)
    offs = np.random.default_rng(1).uniform(-0.05, 0.05, (9, 3))
    pa, pb = a.predict(depth, offs, True), b.predict(depth, offs, True)
    assert not np.allclose(pa, pb)
    assert np.allclose(CostToGoEnsemble([a, b]).predict(depth, offs, True), (pa + pb) / 2, atol=1e-6)
    assert np.allclose(CostToGoEnsemble([a, b], "max").predict(depth, offs, True), np.maximum(pa, pb), atol=1e-6)
    with pytest.raises(ValueError, match="'median'"):
        CostToGoEnsemble([a, b], "median")


def test_fourier_offset_encoding():
    o = torch.tensor([[0.025, -0.05, 0.3], [0.0, 0.01, -1.2]])
    base = offset_features(o)
    assert torch.allclose(base, torch.stack([o[:, 0] / 0.05, o[:, 1] / 0.05, torch.cos(2 * o[:, 2]),
                                             torch.sin(2 * o[:, 2])], -1))
    rich = offset_features(o, 3)
    assert rich.shape == (2, 4 + 6 * 3)
    assert torch.allclose(rich[:, :4], base)
    # half a turn of a parallel-jaw hand is the same hand: the encoding does not see it
    turned = o.clone()
    turned[:, 2] += math.pi
    assert torch.allclose(offset_features(turned, 3), rich, atol=1e-5)
    # the first frequency of u = x / 5 cm = 0.5
    assert torch.allclose(rich[0, 4:6], torch.tensor([math.sin(math.pi / 2), math.cos(math.pi / 2)]), atol=1e-6)
    net = CostToGoNet(CostToGoConfig(offset_frequencies=3)).eval()
    assert net.fc1_offset.in_features == 22
    depth = np.full((64, 64), 0.3, np.float32)
    offs = np.random.default_rng(1).uniform(-0.05, 0.05, (5, 3))
    assert net.predict(depth, offs).shape == (5,)
    with pytest.raises(ValueError, match="offset_frequencies"):
        CostToGoNet(CostToGoConfig(offset_frequencies=-1))


def test_offset_gate_starts_as_the_plain_network_and_lets_each_image_tilt_its_units(tmp_path):
    plain = CostToGoNet().eval()
    gated = CostToGoNet(CostToGoConfig(offset_gate=True)).eval()
    missing, unexpected = gated.load_state_dict(plain.state_dict(), strict=False)
    assert sorted(missing) == ["fc1_gate.bias", "fc1_gate.weight"] and not unexpected
    rng = np.random.default_rng(0)
    a, b = (rng.uniform(0.2, 0.4, (64, 64)).astype(np.float32) for _ in range(2))
    offs = rng.uniform(-0.04, 0.04, (9, 3))
    # the gate starts at zero: the same predictions as the plain network it continues
    for symmetric in (False, True):
        assert np.allclose(gated.predict(a, offs, symmetric), plain.predict(a, offs, symmetric), atol=1e-6)

    def tilt(net, depth):  # the first layer's response to a move in x: the same for every image when plain
        with torch.no_grad():
            f = net.image_features(torch.from_numpy(np.asarray(depth))[None, None])
            pre = net.first_layer(f, torch.tensor([[[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]]))
            return (pre[0, 1] - pre[0, 0]).numpy()

    assert np.allclose(tilt(plain, a), tilt(plain, b), atol=1e-6)
    torch.nn.init.normal_(gated.fc1_gate.weight, 0, 0.05)
    assert not np.allclose(tilt(gated, a), tilt(gated, b), atol=1e-4)
    # batching the offsets of one image still gives each offset's own prediction
    f = gated.predictor(a, True)
    assert np.allclose(np.concatenate([f(offs[:4]), f(offs[4:])]), gated.predict(a, offs, True), atol=1e-6)
    assert np.allclose(gated.predict(a, offs), [gated.predict(a, o[None])[0] for o in offs], atol=1e-6)
    save_model(gated, tmp_path / "g.pt")
    back = load_model(tmp_path / "g.pt")
    assert back.config.offset_gate and np.allclose(back.predict(b, offs), gated.predict(b, offs), atol=1e-6)


def test_weights_round_trip_and_errors(tmp_path):
    net = CostToGoNet()
    save_model(net, tmp_path / "c.pt", {"note": "test"})
    back = load_model(tmp_path / "c.pt")
    d = np.full((64, 64), 0.3, np.float32)
    o = np.zeros((3, 3))
    assert np.allclose(back.predict(d, o), net.predict(d, o))
    rich = CostToGoNet(CostToGoConfig(offset_frequencies=2))
    save_model(rich, tmp_path / "r.pt")
    assert load_model(tmp_path / "r.pt").config.offset_frequencies == 2
    assert np.allclose(load_model(tmp_path / "r.pt").predict(d, o), rich.predict(d, o))
    with pytest.raises(WeightsError, match="not found"):
        load_model(tmp_path / "missing.pt")
    (tmp_path / "c.pt").write_bytes(b"garbage")
    with pytest.raises(WeightsError, match="is not the weights file its c.json was written for"):
        load_model(tmp_path / "c.pt")
    meta = json.loads((tmp_path / "c.json").read_text())  # a JSON of before the hashes: the file itself is checked
    (tmp_path / "c.json").write_text(json.dumps({k: v for k, v in meta.items() if not k.endswith("sha256")}))
    with pytest.raises(WeightsError, match="cannot load"):
        load_model(tmp_path / "c.pt")


def test_gpd_detector_grasps_a_box_across_its_short_side():
    from drake_grasp.core.pointcloud import detect_top_grasps

    rng = np.random.default_rng(0)
    # a 3 x 8 x 4 cm box (short side along world x) on the table, seen from above: its top face
    # and the table around it
    top = np.column_stack([rng.uniform(-0.015, 0.015, 800), rng.uniform(-0.04, 0.04, 800), np.full(800, 0.04)])
    table = rng.uniform(-0.15, 0.15, (4000, 2))
    table = table[(np.abs(table[:, 0]) > 0.016) | (np.abs(table[:, 1]) > 0.041)]
    pts = np.vstack([top, np.column_stack([table, np.zeros(len(table))])]) + [0.5, 0.1, 0.0]
    found = detect_top_grasps(pts, rng)
    assert found
    (x, y, th), _ = found[0]
    assert abs(x - 0.5) < 0.005  # centred across the short side
    assert abs(y - 0.1) < 0.03  # the 2 cm pads fully on the 8 cm long top
    assert abs(wrap_half_turn(th)) < math.radians(20)  # closing along x, across the 3 cm side


def _cube_and_cylinder_views(rng, n_images):
    """Rendered wrist views (`scene_images`) of a cube beside a cylinder, and the scene's true grasps."""
    from drake_grasp.visuomotor import dataset as vd
    from drake_grasp.core.scene import Placed, SceneRenderer, resting_pose
    from drake_grasp.visuomotor.station import visuomotor_scenario

    cube, cyl = get_object("cube"), get_object("cylinder")
    placed = [Placed(cube, "cube", resting_pose(cube, (0, 0, 0), 0.2, (0.45, 0.12))),
              Placed(cyl, "cylinder", resting_pose(cyl, (0, 0, 0), 0.0, (0.52, 0.15)))]
    r = SceneRenderer({"cube": cube, "cylinder": cyl}, visuomotor_scenario())
    grasps = true_grasps([(p.model, p.X_WO) for p in placed])
    return vd.scene_images(rng, placed, r, grasps, n_images), grasps


def _labelled_views(n_images=12, n_offsets=256):
    """Rendered wrist depth images of a cube-and-cylinder scene with dense offsets and their true costs."""
    from drake_grasp.visuomotor import dataset as vd

    rng = np.random.default_rng(4)
    data, grasps = _cube_and_cylinder_views(rng, n_images)
    offs = [vd.sample_offsets(rng, n_offsets) for _ in range(n_images)]
    truth = [cost_to_go(compose(h, o), grasps.poses) for h, o in zip(data["hand"], offs)]
    return data["depth"].astype(np.float32), offs, truth


def test_symmetric_prediction_maps_offsets_with_the_image():
    """The four views' offsets are mapped as the image is (a wrong pairing would average four
    different scenes' costs): with the shipped weights, the symmetric mean is no worse than one view,
    each mirrored view alone agrees with the truth about as well as the plain one, and pairing the
    u mirror with y -> -y instead of x -> -x is clearly worse."""
    from drake_grasp.core.paths import DEFAULT_COSTTOGO

    net = load_model(DEFAULT_COSTTOGO)
    depths, offs, truth = _labelled_views()
    views = {"u mirror": (np.s_[:, ::-1], [-1, 1, -1]), "v mirror": (np.s_[::-1, :], [1, -1, -1]),
             "half turn": (np.s_[::-1, ::-1], [-1, -1, 1]), "u mirror, wrong pairing": (np.s_[:, ::-1], [1, -1, -1])}
    err = {k: [] for k in ["plain", "symmetric", *views]}
    for d, o, t in zip(depths, offs, truth):
        err["plain"].append(np.abs(net.predict(d, o) - t).mean())
        err["symmetric"].append(np.abs(net.predict(d, o, symmetric=True) - t).mean())
        for k, (view, sign) in views.items():
            err[k].append(np.abs(net.predict(d[view].copy(), o * sign) - t).mean())
    e = {k: float(np.mean(v)) for k, v in err.items()}
    assert e["symmetric"] <= 1.05 * e["plain"], e
    for k in ("u mirror", "v mirror", "half turn"):
        assert e[k] < 1.4 * e["plain"], (k, e)
    assert e["u mirror, wrong pairing"] > 2 * e["u mirror"], e
    # and the mean is the same whichever of the four views it is given
    d, o = depths[0], offs[0]
    assert np.allclose(net.predict(d[::-1, ::-1].copy(), o * [-1, -1, 1], symmetric=True),
                       net.predict(d, o, symmetric=True), atol=1e-5)
    # the symmetric cost is the four views' mean
    four = np.stack([net.predict(d, o)] + [net.predict(d[view].copy(), o * sign)
                                           for view, sign in list(views.values())[:3]])
    assert np.allclose(net.predictor(d, symmetric=True)(o), four.mean(0), atol=1e-5)


def test_on_policy_collection_and_training_on_it(tmp_path, monkeypatch, capsys):
    """A DAgger round in small: closed-loop approaches on training shapes give labelled images taken
    from the actual hand (the table in each image lies at the recorded camera height), a folder is
    tied to the weights that drove it, and training continues from weights on both data sets."""
    import json

    from drake_grasp.cli.app import main
    from drake_grasp.visuomotor import onpolicy as onp
    from drake_grasp.visuomotor.dataset import generate, load
    from drake_grasp.visuomotor.trial import trial_pool
    from drake_grasp.core.paths import DEFAULT_COSTTOGO, DEFAULT_VISUOMOTOR_NETWORKS, ROOT

    # the experiments' held-out shapes never drive a collection
    held_out = {k for k in trial_pool() if "@" not in k}
    assert held_out and not held_out & set(onp.training_pool())
    monkeypatch.setattr(onp, "TRIALS_PER_CHUNK", 1)
    monkeypatch.setattr(onp, "ITERATIONS", 6)
    out = tmp_path / "onp"
    s = onp.collect(out, 2, None, seed=3, workers=1, progress=False)  # driven by the default pair
    assert s["trials"] == 2 and s["written"] == 12  # every image of 6 iterations x 2 approaches
    meta = json.loads((out / "collection.json").read_text())
    pair = [str(w.relative_to(ROOT)) for w in DEFAULT_VISUOMOTOR_NETWORKS]  # as a command names them
    assert meta["weights"] == pair and meta["ensemble"] == "max" and meta["hard_offsets"] == onp.HARD_OFFSETS > 0
    z = np.load(out / "chunk_00000.npz")
    assert z["depth"].shape == (6, 64, 64) and z["cost"].shape == (6, 10) and not z["unseen"].any()
    # the last HARD_OFFSETS offsets of an image are the driving pair's favourites: cheaper, as the
    # controller costs them, than nine in ten offsets of the action box
    from drake_grasp.visuomotor.config import PolicyConfig
    from drake_grasp.visuomotor.dataset import sample_offsets
    from drake_grasp.visuomotor.trial import default_model

    pair, rng, TURN_COST = default_model(), np.random.default_rng(0), PolicyConfig().turn_cost_m_per_rad
    for d, o in zip(z["depth"].astype(np.float32), z["offsets"]):
        f = pair.predictor(d, symmetric=True)
        u = sample_offsets(rng, 1000)
        bar = np.quantile(f(u) + TURN_COST * np.abs(u[:, 2]), 0.1)
        hard = o[-onp.HARD_OFFSETS:]
        assert np.all(f(hard) + TURN_COST * np.abs(hard[:, 2]) < bar)
    for d, h in zip(z["depth"].astype(np.float32), z["camera_height"]):
        table = np.percentile(d[d > 0], 95)  # the far plane: the table (z = 0) under the actual camera
        assert table == pytest.approx(h, abs=0.006)
    assert np.all(z["cost"] >= 0) and np.any(z["cost"] < 0.03)  # offsets near true grasps among them
    with pytest.raises(onp.CollectionError, match="seed"):
        onp.collect(out, 2, None, seed=4, workers=1, progress=False)
    assert load(out).depth.shape[0] == 12

    offline = tmp_path / "off"
    generate(offline, 128, seed=2, workers=1, progress=False)
    w = tmp_path / "c.pt"
    assert main(["train", "visuomotor", "--data", str(offline), "--extra-data", str(out), "--extra-data", str(out),
                 "--out", str(w)]) == 2
    assert "given twice" in capsys.readouterr().err
    assert main(["train", "visuomotor", "--data", str(offline), "--extra-data", str(out), "--init", str(DEFAULT_COSTTOGO),
                 "--epochs", "1", "--lr", "1e-5", "--out", str(w), "--threads", "1"]) == 0
    meta = json.loads(w.with_suffix(".json").read_text())
    assert meta["init"] == str(DEFAULT_COSTTOGO) and meta["extra_data"][0]["images"] == 12
    card = w.with_suffix(".md").read_text()
    assert "on-policy" in card and "--on-policy --weights" in card and "Continued from" in card
    # continued, not restarted: at a tiny learning rate the weights stay near the initial ones
    a, b = load_model(DEFAULT_COSTTOGO).state_dict(), load_model(w).state_dict()
    assert all(torch.allclose(a[k], b[k], atol=1e-2) for k in a)
    assert meta["device"] == "cpu"
    # a plain network continued with the offset gate added (at zero: it starts where the plain one is)
    g = tmp_path / "g.pt"
    assert main(["train", "visuomotor", "--data", str(offline), "--init", str(DEFAULT_COSTTOGO), "--offset-gate",
                 "--epochs", "1", "--lr", "1e-5", "--out", str(g), "--threads", "1"]) == 0
    gated = load_model(g)
    assert gated.config.offset_gate and json.loads(g.with_suffix(".json").read_text())["config"]["offset_gate"]
    c = gated.state_dict()
    assert all(torch.allclose(a[k], c[k], atol=1e-2) for k in a) and c["fc1_gate.weight"].abs().max() < 1e-2
    if not torch.cuda.is_available():  # a device that is not there: a clear error, nothing written
        capsys.readouterr()
        w2 = tmp_path / "gpu.pt"
        assert main(["train", "visuomotor", "--data", str(offline), "--epochs", "1", "--out", str(w2),
                     "--device", "cuda"]) == 2
        assert "no CUDA device" in capsys.readouterr().err and not w2.exists()


def test_grasp_clearance_cases():
    from drake_grasp.core.pointcloud import HALF_OPEN, grasp_clearance

    rng = np.random.default_rng(1)

    def box_top(cx, cy, hx, hy, z, n=600):
        return np.column_stack([rng.uniform(cx - hx, cx + hx, n), rng.uniform(cy - hy, cy + hy, n), np.full(n, z)])

    target = box_top(0.0, 0.0, 0.015, 0.03, 0.04)  # a 3 x 6 cm box, 4 cm tall
    across = np.array([[0.0, 0.0, 0.0]])  # closing along x, across the 3 cm side
    assert grasp_clearance(target, across)[0]
    # nothing between the pads: the hand over the bare table beside the box
    assert not grasp_clearance(target, np.array([[0.12, 0.0, 0.0]]))[0]
    # closing along y: the 6 cm side fits the 9 cm stroke
    assert grasp_clearance(target, np.array([[0.0, 0.0, math.pi / 2]]))[0]
    # a neighbour standing where a finger comes down blocks the grasp; low enough, it does not
    # (the pads stop 2 cm below the target's top)
    finger = HALF_OPEN + 0.005
    tall = np.vstack([target, box_top(finger, 0.0, 0.004, 0.03, 0.03)])
    low = np.vstack([target, box_top(finger, 0.0, 0.004, 0.03, 0.003)])
    assert not grasp_clearance(tall, across)[0]
    assert grasp_clearance(low, across)[0]
    # the same neighbour along the other axis is out of the fingers' way
    assert grasp_clearance(tall, np.array([[0.0, 0.0, math.pi / 2]]))[0]
    # no points above the table: nothing is clear
    assert not grasp_clearance(np.zeros((0, 3)), across).any()


def test_offline_data_records_its_seed_and_cards_cite_extra_data(tmp_path, capsys):
    """A generated folder records the command that made it; resuming it with another seed is an
    error that writes nothing; a second generated folder trained on as --extra-data is cited in
    the model card with its own command and held-out figure."""
    import json

    from drake_grasp.cli.app import main
    from drake_grasp.visuomotor.dataset import generate

    a, b = tmp_path / "a", tmp_path / "b"
    generate(a, 128, seed=2, workers=1, progress=False)
    meta = json.loads((a / "collection.json").read_text())
    assert meta["seed"] == 2 and meta["images"] == 128 and "--seed 2" in meta["command"]
    with pytest.raises(ValueError, match="seed 2"):
        generate(a, 256, seed=3, workers=1, progress=False)
    assert sorted(p.name for p in a.glob("chunk_*.npz")) == ["chunk_00000.npz"]
    generate(b, 128, seed=3, workers=1, progress=False)
    w = tmp_path / "c.pt"
    assert main(["train", "visuomotor", "--data", str(a), "--extra-data", str(b), "--epochs", "1",
                 "--out", str(w), "--threads", "1"]) == 0
    card = w.with_suffix(".md").read_text()
    assert f"--out {a} --images 128 --seed 2" in card and f"--out {b} --images 128 --seed 3" in card
    assert "on-policy" not in card and f"| image-wise ({b}, held-out scenes of seen shapes)" in card
    # the folders' records travel in the weights' JSON: the card is the same without the data
    from drake_grasp.visuomotor.card import write_costtogo_card

    (a / "collection.json").unlink()
    (b / "collection.json").unlink()
    assert write_costtogo_card(w).read_text() == card
    (a / "collection.json").write_text(json.dumps(meta))  # as it was, for the resume check below
    assert main(["dataset", "visuomotor", "--out", str(a), "--images", "128", "--seed", "5"]) == 2
    assert "collection.json" in capsys.readouterr().err


def test_labels_of_another_metric_are_refused_and_relabelled_in_place(tmp_path, monkeypatch, capsys):
    """A folder whose labels are of an older cost metric does not load (the error names the file
    and the fix); --relabel rebuilds its scenes from the seed and writes the labels a fresh
    generation writes, keeping the images; a second relabel has nothing to do."""
    import json

    from drake_grasp.cli.app import main
    from drake_grasp.visuomotor.dataset import generate, load
    from drake_grasp.visuomotor import cost as costtogo

    a = tmp_path / "a"
    generate(a, 128, seed=2, workers=1, progress=False)
    fresh = dict(np.load(a / "chunk_00000.npz"))
    # the folder as metric version 1 wrote it: other labels, no version recorded
    z = dict(fresh)
    z["cost"] = z["cost"] * 2 + 0.01
    del z["metric_version"]
    np.savez_compressed(a / "chunk_00000.npz", **z)
    meta = json.loads((a / "collection.json").read_text())
    del meta["metric_version"]
    (a / "collection.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"collection.json: labels of cost metric version 1, not 2; relabel"):
        load(a)
    assert main(["dataset", "visuomotor", "--relabel", "--out", str(a), "--workers", "1"]) == 0
    assert "1 of 1 chunks" in capsys.readouterr().out
    z = np.load(a / "chunk_00000.npz")
    assert np.array_equal(z["depth"], fresh["depth"]) and np.allclose(z["cost"], fresh["cost"], atol=1e-7)
    assert int(z["metric_version"]) == costtogo.METRIC_VERSION and len(load(a)) == 128
    assert main(["dataset", "visuomotor", "--relabel", "--out", str(a), "--workers", "1"]) == 0
    assert "0 of 1 chunks" in capsys.readouterr().out
    # a chunk whose scenes do not rebuild from the seed is refused, not mislabelled
    meta = json.loads((a / "collection.json").read_text())
    (a / "collection.json").write_text(json.dumps({**meta, "seed": 9, "metric_version": 1}))
    z = dict(np.load(a / "chunk_00000.npz"))
    z["metric_version"] = np.array(1)
    np.savez_compressed(a / "chunk_00000.npz", **z)
    assert main(["dataset", "visuomotor", "--relabel", "--out", str(a), "--workers", "1"]) == 2
    assert "do not match the chunk" in capsys.readouterr().err


def test_every_shipped_network_has_a_card_and_loads_as_a_state_dict():
    """models/: each .pt comes with its config (.json) and model card (.md, naming the training
    command and a held-out metric) and loads with its architecture's loader."""
    import json

    from drake_grasp.visuomotor import costtogo
    from drake_grasp.niryo import grconvnet
    from drake_grasp.core.paths import DEFAULT_COSTTOGO

    loaders = {"CostToGoNet": costtogo.load_model, "GRConvNet": grconvnet.load_model}
    weights = sorted(DEFAULT_COSTTOGO.parent.glob("*.pt"))
    assert DEFAULT_COSTTOGO in weights
    for w in weights:
        meta = json.loads(w.with_suffix(".json").read_text())
        card = w.with_suffix(".md").read_text()
        assert "drake-grasp train" in card and "held-out" in card.lower(), w
        assert isinstance(loaders[meta["architecture"]](w), torch.nn.Module), w


def test_card_of_hold_checked_data_says_so_and_remeasures_on_its_own_data(tmp_path, monkeypatch):
    """A card whose data folder was collected with --holds names the hold tables (folder, count, hash) its
    labels kept grasps from, and its re-measure command reads that folder, not data/visuomotor."""
    from drake_grasp.visuomotor.card import write_costtogo_card

    monkeypatch.chdir(tmp_path)
    data = tmp_path / "data" / "vm_holds"
    data.mkdir(parents=True)
    holds = {"dir": "results/holds", "height": "executed", "tables": 268, "sha256": "ab" * 32}
    (data / "collection.json").write_text(json.dumps(
        {"command": "drake-grasp dataset visuomotor --out data/vm_holds --holds results/holds", "holds": holds}))
    (tmp_path / "models").mkdir()
    w = tmp_path / "models" / "net.pt"
    save_model(CostToGoNet(CostToGoConfig()), w)
    meta = {"config": {"conv1": 32, "conv2": 32, "hidden": 256}, "data": "data/vm_holds", "images": 8,
            "metric_version": 2, "command": "drake-grasp train visuomotor --data data/vm_holds"}
    w.with_suffix(".json").write_text(json.dumps(meta))
    card = write_costtogo_card(w).read_text()
    assert "held in the gripper-only physics test" in card and "268 hold tables in results/holds" in card
    assert "sha256 abababababababab" in card
    assert "--data data/vm_holds --weights models/net.pt" in card
    meta["data"] = "data/plain"
    w.with_suffix(".json").write_text(json.dumps(meta))
    assert "held in the" not in write_costtogo_card(w).read_text()


def test_stop_after_repeats_a_run_that_a_minutes_budget_stopped(tmp_path, monkeypatch, capsys, request):
    """The cost network's trainer as GR-ConvNet's: --stop-after K is the budgeted run that stopped
    after epoch K (same weights and losses), recorded in the weights' JSON; a K outside the schedule
    is one line before any data."""
    import itertools
    import types

    from drake_grasp.cli.app import main
    from drake_grasp.core import training as core_training
    from drake_grasp.visuomotor import costtogo as C
    from drake_grasp.visuomotor.dataset import generate, load

    generate(tmp_path / "d", 128, seed=2, workers=1, progress=False)
    data = load(tmp_path / "d")
    cfg = CostToGoConfig(conv1=4, conv2=4, hidden=16)
    kw = dict(batch_size=64, lr=1e-3, seed=1, log=lambda m: None, config=cfg)
    threads = torch.get_num_threads()
    request.addfinalizer(lambda: torch.set_num_threads(threads))
    torch.set_num_threads(1)
    clock = itertools.count(0.0, 60.0)  # a minute an epoch: a 2.5 min budget stops after epoch 2 of 4
    monkeypatch.setattr(core_training, "time", types.SimpleNamespace(perf_counter=lambda: next(clock)))
    budget, ib = C.train(data, epochs=4, max_minutes=2.5, **kw)
    monkeypatch.undo()
    stopped, istop = C.train(data, epochs=4, stop_after=2, **kw)
    losses = lambda info: [h["train_l1_m"] for h in info["history"]]  # noqa: E731
    assert len(ib["history"]) == 2 and losses(istop) == losses(ib)
    assert all(torch.equal(a, b) for a, b in zip(budget.state_dict().values(), stopped.state_dict().values()))
    w = tmp_path / "w.pt"
    assert main(["train", "visuomotor", "--data", str(tmp_path / "d"), "--epochs", "3", "--stop-after", "1",
                 "--conv1", "4", "--conv2", "4", "--hidden", "16", "--out", str(w), "--threads", "1"]) == 0
    meta = json.loads(w.with_suffix(".json").read_text())
    assert meta["stop_after"] == 1 and meta["epochs"] == 3 and len(meta["history"]) == 1
    capsys.readouterr()
    assert main(["train", "visuomotor", "--data", str(tmp_path / "none"), "--epochs", "3", "--stop-after", "4",
                 "--out", str(tmp_path / "x.pt")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "error: --stop-after 4: must be an epoch of the schedule, 1 to --epochs 3"]
    assert not (tmp_path / "x.pt").exists()


def test_a_cost_network_run_stopped_by_signals_and_resumed_ends_as_one_never_stopped(tmp_path, monkeypatch, capsys,
                                                                                      request):
    """As GR-ConvNet's trainer: SIGTERM mid-epoch, SIGINT on an epoch's last step, SIGINT in the
    last epoch's validation; each stop writes the checkpoint and says where, each resume goes on,
    and the last weights and history equal an uninterrupted run's to the bit (same machine, torch
    and threads). The command refuses a lost, foreign or clashing checkpoint in one line."""
    import os
    import signal

    from drake_grasp.cli.app import main
    from drake_grasp.core.store import Interrupted
    from drake_grasp.visuomotor import costtogo as C
    from drake_grasp.visuomotor.dataset import generate, load

    generate(tmp_path / "d", 128, seed=2, workers=1, progress=False)
    data = load(tmp_path / "d")
    n_train = len(C.training_sets(data)[0])
    bs = 16
    batches = -(-n_train // bs)
    assert batches >= 4
    kw = dict(epochs=3, batch_size=bs, lr=1e-3, seed=1, log=lambda m: None,
              config=CostToGoConfig(conv1=4, conv2=4, hidden=16))
    threads = torch.get_num_threads()
    request.addfinalizer(lambda: torch.set_num_threads(threads))
    torch.set_num_threads(1)  # the runs compared to the bit
    real_forward, calls = C.CostToGoNet.forward, []

    def counting(at=None, sig=None):
        def forward(self, *a, **k):
            calls.append(1)
            if len(calls) == at:
                os.kill(os.getpid(), sig)  # arrives inside the step: the step finishes, then the run stops
            return real_forward(self, *a, **k)
        return forward

    monkeypatch.setattr(C.CostToGoNet, "forward", counting())
    whole, iwhole = C.train(data, **kw)
    per_epoch = len(calls) // 3  # the training batches and the validation's
    assert len(calls) == 3 * per_epoch and per_epoch > batches and len(iwhole["history"]) == 3

    ckpt = tmp_path / "w.pt.resume"
    calls.clear()
    monkeypatch.setattr(C.CostToGoNet, "forward", counting(per_epoch + 2, signal.SIGTERM))  # epoch 2, step 2
    with pytest.raises(Interrupted, match=rf"interrupted \(SIGTERM\): epoch 2 of 3, {2 * bs} of {n_train} images "
                                          r"done, saved in .*w\.pt\.resume; the same command with --resume goes on"):
        C.train(data, checkpoint=ckpt, checkpoint_minutes=0.0, **kw)
    assert "SIGTERM: stopping after this step, writing the checkpoint" in capsys.readouterr().err
    with pytest.raises(ValueError, match=rf"--stop-after 1: the checkpoint .*w\.pt\.resume is past it \(epoch 2, "
                                         rf"{2 * bs} images done\)"):
        C.train(data, checkpoint=ckpt, resume=True, stop_after=1, **kw)
    with pytest.raises(ValueError, match=r"is another run's checkpoint \(checkpoint -> this command: lr: 0.001 -> 0.01"):
        C.train(data, checkpoint=ckpt, resume=True, **dict(kw, lr=1e-2))
    lines = []
    for at, where in ((batches - 2, rf"epoch 3 of 3, 0 of {n_train} images done"),  # epoch 2's last step
                      (batches + 1, r"the training is finished and saved in .*; the same command with --resume "
                                    r"goes on to the held-out evaluation")):  # epoch 3's validation
        calls.clear()
        monkeypatch.setattr(C.CostToGoNet, "forward", counting(at, signal.SIGINT))
        with pytest.raises(Interrupted, match=r"\(SIGINT\): " + where):
            C.train(data, checkpoint=ckpt, resume=True, **dict(kw, log=lines.append))
    assert any(m.startswith(f"resuming from {ckpt}: epoch 2, {2 * bs} of {n_train} images done") for m in lines)
    monkeypatch.setattr(C.CostToGoNet, "forward", real_forward)
    resumed, iresumed = C.train(data, checkpoint=ckpt, resume=True, **kw)
    assert all(torch.equal(a, b) for a, b in zip(whole.state_dict().values(), resumed.state_dict().values()))
    strip = lambda info: [{k: v for k, v in h.items() if k != "minutes"} for h in info["history"]]  # noqa: E731
    assert strip(iresumed) == strip(iwhole) and iresumed["best_epoch"] == iwhole["best_epoch"]
    assert [(r["epoch"], r["image"]) for r in iresumed["resumed"]] == [(2, 2 * bs), (3, 0), (4, 0)]
    assert iresumed["environment"] == iresumed["resumed"][-1]["environment"]
    assert iresumed["environment"]["threads"] == 1

    # the command: --resume without a checkpoint, a checkpoint without --resume, both flags
    w, d = tmp_path / "cli.pt", str(tmp_path / "d")
    base = ["train", "visuomotor", "--data", d, "--epochs", "2", "--conv1", "4", "--conv2", "4", "--hidden", "16",
            "--batch-size", str(bs), "--out", str(w), "--threads", "1"]
    capsys.readouterr()
    assert main(base + ["--resume"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"error: --resume: {w}.resume: no such checkpoint (it is written while a run trains and removed when it finishes)"]
    ckpt.rename(f"{w}.resume")  # another run's (3 epochs, other sizes): refused in one line
    assert main(base + ["--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: --resume: {w}.resume is another run's checkpoint")
    assert main(base) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"error: --out {w}: {w}.resume holds an interrupted run of it; --resume goes on from there, --force starts "
        "again and replaces it"]
    assert main(base + ["--resume", "--force"]) == 2
    assert "give one of them" in capsys.readouterr().err
    assert main(base + ["--force"]) == 0  # starts again; the finished run removes its checkpoint
    assert w.exists() and not Path(f"{w}.resume").exists()
    assert json.loads(w.with_suffix(".json").read_text())["environment"]["threads"] == 1


def test_cards_say_how_many_sittings_a_resumed_run_took():
    """core.training.sittings, as both model cards quote it: nothing for a run never stopped; the
    sittings and where each resumed, and whether all ran on the same threads, torch and kernels."""
    from drake_grasp.core.training import sittings

    env = {"threads": 2, "torch": "2.13.0+cpu", "cpu_capability": "AVX2"}
    assert sittings({"environment": env}) is None
    same = {"environment": env, "resumed": [{"epoch": 2, "image": 32, "environment": env}]}
    assert sittings(same) == ("trained in 2 sittings, resumed from its checkpoint at epoch 2, image 32 (all on the "
                              "same threads, torch and CPU kernels: one sitting's weights)")
    other = {"environment": env, "resumed": [{"epoch": 2, "image": 32, "environment": env},
                                             {"epoch": 4, "image": 0, "environment": dict(env, cpu_capability="AVX512")}]}
    assert sittings(other).startswith("trained in 3 sittings, resumed from its checkpoint at epoch 2, image 32; "
                                      "epoch 4, image 0 (not all on the same recorded threads")
