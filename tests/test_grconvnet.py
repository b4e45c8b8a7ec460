"""GR-ConvNet: shapes and size, one preprocessing path, Cornell loader, weight files."""

import json
import math

import cv2
import numpy as np
import pytest
import torch

from drake_grasp.niryo.dataset import find_samples, image_wise_split, object_wise_split
from drake_grasp.niryo.rectangles import GraspRectangle, cornell_correct, write_cornell
from drake_grasp.niryo.grconvnet import GRConvNet, GRConvNetConfig, WeightsError, count_parameters, load_model, save_model
from drake_grasp.niryo.preprocess import crop_transform, decode, grasp_targets, network_input, transform_rect


def test_parameter_counts_match_the_paper():
    assert count_parameters(GRConvNet(GRConvNetConfig(channels=32))) == 1_900_900
    assert count_parameters(GRConvNet(GRConvNetConfig(channels=16))) == 479_156


@pytest.mark.parametrize("modality, n", [("rgbd", 4), ("depth", 1)])
def test_forward_shapes(modality, n):
    net = GRConvNet(GRConvNetConfig(channels=8, modality=modality)).eval()
    outs = net(torch.zeros(2, n, 224, 224))
    assert [tuple(o.shape) for o in outs] == [(2, 1, 224, 224)] * 4


def test_targets_decode_back_to_the_rectangle():
    cfg = GRConvNetConfig()
    r = GraspRectangle(120, 90, math.radians(35), 60, 24)
    t = grasp_targets([r], cfg)
    assert t[0].max() == 1.0 and t[3].max() == pytest.approx(60 / cfg.width_norm)
    rects, _ = decode([t[k] for k in range(4)], cfg, n=1)
    assert len(rects) == 1 and cornell_correct(rects[0], [r])
    assert rects[0].width == pytest.approx(60, rel=0.05)


def test_the_default_ranking_prefers_a_peak_whose_angle_is_certain():
    """Two peaks: the higher quality where the angle vector is short (the network torn between two
    angles), the lower where it is long. Ranked by quality the first wins; by quality x angle
    certainty (the default) the second, and its score is its quality x the vector's length."""
    cfg = GRConvNetConfig()
    q, c, s, w = (np.zeros((224, 224), np.float32) for _ in range(4))
    w[:] = 40 / cfg.width_norm
    q[61:70, 61:70], c[61:70, 61:70] = 0.9, 0.3  # torn: |(cos, sin)| = 0.3
    q[151:160, 151:160], s[151:160, 151:160] = 0.7, 1.0  # certain: 45 degrees
    by_quality, _ = decode([q, c, s, w], cfg, n=2, ranking="quality")
    default, _ = decode([q, c, s, w], cfg, n=2)
    assert [(r.x, r.y) for r in by_quality] == [(65, 65), (155, 155)]
    assert [(r.x, r.y) for r in default] == [(155, 155), (65, 65)]
    assert default[0].angle == pytest.approx(math.radians(45), abs=1e-3)
    assert default[0].quality == pytest.approx(by_quality[1].quality, rel=1e-6)
    assert default[1].quality == pytest.approx(0.3 * by_quality[0].quality, rel=1e-6)
    with pytest.raises(ValueError, match="ranking must be one of"):
        decode([q, c, s, w], cfg, ranking="best")


def test_the_angle_correct_quality_target_keeps_only_pixels_whose_predicted_angle_is_within_30_degrees():
    from drake_grasp.niryo.grconvnet import angle_correct_quality

    target = math.radians(10)
    tq = torch.ones(5)
    tc, ts = torch.full((5,), math.cos(2 * target)), torch.full((5,), math.sin(2 * target))
    pred = torch.tensor([10.0, 38.0, 42.0, -19.0, 100.0]).deg2rad()  # off by 0, 28, 32, 29, 90 degrees
    # the network's vector need not be unit length: only its direction counts
    c, s = 0.4 * torch.cos(2 * pred), 0.4 * torch.sin(2 * pred)
    assert angle_correct_quality(tq, tc, ts, c, s).tolist() == [1.0, 1.0, 0.0, 1.0, 0.0]
    assert angle_correct_quality(torch.zeros(5), tc, ts, c, s).tolist() == [0.0] * 5  # no grasp stays none
    net = GRConvNet(GRConvNetConfig(channels=4)).eval()
    x = torch.zeros(1, 4, 224, 224)
    with torch.no_grad():
        _, c, s, _ = net(x)
    # the target angle 90 degrees from the network's everywhere: the whole quality target drops to 0
    t = [torch.ones_like(c), -c, -s, torch.zeros_like(c)]
    zero = [torch.zeros_like(c), -c, -s, torch.zeros_like(c)]
    assert net.loss(x, t, quality_target="angle_correct").item() == pytest.approx(net.loss(x, zero).item(), rel=1e-6)
    assert net.loss(x, t).item() != pytest.approx(net.loss(x, zero).item(), rel=1e-6)  # the published target differs
    with pytest.raises(ValueError, match="quality_target must be one of"):
        net.loss(x, t, quality_target="best")


def test_the_ranking_term_is_small_when_the_highest_peak_is_right_and_grows_with_a_higher_wrong_one():
    from drake_grasp.niryo.grconvnet import peak_ranking_loss

    s = 64
    tq = torch.zeros(1, 1, s, s)
    tq[..., 10:16, 10:16] = 1.0  # one rectangle's core, target angle 0 (cos 2θ = 1)
    tc, ts = torch.ones_like(tq), torch.zeros_like(tq)
    c, sn = torch.ones_like(tq), torch.zeros_like(tq)  # the network's angle: right everywhere

    def q_with(right: float, wrong: float):
        q = torch.zeros(1, 1, s, s)
        q[..., 10:16, 10:16] = right
        q[..., 40:46, 40:46] = wrong  # a peak where there is no grasp
        return q

    good = peak_ranking_loss(q_with(1.0, 0.5), tq, tc, ts, c, sn).item()
    bad = peak_ranking_loss(q_with(0.5, 1.0), tq, tc, ts, c, sn).item()
    worse = peak_ranking_loss(q_with(0.5, 1.5), tq, tc, ts, c, sn).item()
    assert 0 <= good < 0.1 < bad < worse
    # the same right peak, but with the network's angle 90 degrees off there: it no longer counts as
    # right, unless no pixel's angle is right (then the whole core does)
    c2 = c.clone()
    c2[..., 10:13, 10:16] = -1.0
    assert peak_ranking_loss(q_with(1.0, 0.5), tq, tc, ts, c2, sn).item() > good
    assert peak_ranking_loss(q_with(1.0, 0.5), tq, tc, ts, -c, sn).item() == pytest.approx(good, abs=1e-6)
    # an image without a grasp adds nothing, and the term has a gradient on the quality map
    q = q_with(0.5, 1.0).requires_grad_()
    assert peak_ranking_loss(q, torch.zeros_like(tq), tc, ts, c, sn).item() == 0.0
    peak_ranking_loss(q, tq, tc, ts, c, sn).backward()
    assert q.grad[..., 42, 42] > 0 > q.grad[..., 12, 12]  # down on the wrong peak, up on the right one
    net = GRConvNet(GRConvNetConfig(channels=4)).eval()
    x = torch.zeros(1, 4, 224, 224)
    with torch.no_grad():
        q0, c0, s0, _ = net(x)
    t = [torch.zeros_like(q0), c0, s0, torch.zeros_like(q0)]
    t[0][..., 100:110, 100:110] = 1.0
    assert net.loss(x, t, quality_target="ranked").item() > net.loss(x, t).item()


def test_crop_transform_moves_rectangles_with_the_content():
    M = crop_transform((300, 200), 224, rotation=math.radians(30), zoom=0.5)
    r = transform_rect(GraspRectangle(300, 200, 0.1, 20, 10), M)
    assert (r.x, r.y) == pytest.approx((112, 112))
    assert r.angle == pytest.approx(0.1 + math.radians(30))
    assert r.width == pytest.approx(40)


def test_network_input_handles_invalid_depth_and_is_normalised():
    cfg = GRConvNetConfig()
    rgb = np.full((480, 640, 3), 128, np.uint8)
    depth = np.full((480, 640), 0.40, np.float32)
    depth[200:280, 280:360] = 0.35  # an object
    depth[100:110, :] = 0.0
    depth[300, 300] = np.nan
    depth[10, 10] = np.inf
    x = network_input(rgb, depth, crop_transform((320, 240), 224), cfg)
    assert x.shape == (4, 224, 224) and np.all(np.isfinite(x))
    assert x[0].min() >= -1 and x[0].max() <= 1 and x[0][112, 112] < x[0][5, 5]


def write_tiny_cornell(root, with_meta):
    rng = np.random.default_rng(0)
    for i in range(6):
        folder = root / f"{i // 3 + 1:02d}"
        folder.mkdir(parents=True, exist_ok=True)
        stem = folder / f"pcd{100 + i:04d}"
        cv2.imwrite(str(stem) + "r.png", rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
        cv2.imwrite(str(stem) + "d.tiff", np.full((48, 64), 0.5, np.float32))
        write_cornell(str(stem) + "cpos.txt", [GraspRectangle(32, 24, 0.2 * i, 20, 8)])
        write_cornell(str(stem) + "cneg.txt", [GraspRectangle(10, 10, 0.0, 8, 4)])
        if with_meta:
            (folder / f"pcd{100 + i:04d}camera.json").write_text(
                json.dumps({"workspace_center_px": [30, 20], "split": "unseen" if i == 5 else "seen"}))


def test_loader_reads_cornell_folders(tmp_path):
    write_tiny_cornell(tmp_path / "cornell", with_meta=False)
    samples = find_samples(tmp_path / "cornell")
    assert [s.name for s in samples] == [f"pcd{100 + i:04d}" for i in range(6)]
    rgb, depth, rects = samples[2].load()
    assert rgb.shape == (48, 64, 3) and depth.dtype == np.float32 and len(rects) == 1
    assert rects[0].angle == pytest.approx(0.4, abs=1e-3)
    assert samples[0].center_px(rgb.shape) == (32.0, 24.0)  # image centre without camera.json
    train, test = image_wise_split(samples, 0.34, seed=1)
    assert len(test) == 2 and len(train) == 4 and not set(s.name for s in train) & set(s.name for s in test)
    with pytest.raises(ValueError, match="object labels"):
        object_wise_split(samples)


def test_loader_object_wise_split_on_project_data(tmp_path):
    write_tiny_cornell(tmp_path / "ours", with_meta=True)
    samples = find_samples(tmp_path / "ours")
    train, test = object_wise_split(samples)
    assert [s.name for s in test] == ["pcd0105"] and len(train) == 5
    assert samples[0].center_px((48, 64, 3)) == (30, 20)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no Cornell-format samples"):
        find_samples(tmp_path / "empty")
    with pytest.raises(ValueError, match="no such dataset folder"):
        find_samples(tmp_path / "nothing_here")


def test_weights_round_trip_and_clear_errors(tmp_path):
    net = GRConvNet(GRConvNetConfig(channels=8))
    p = save_model(net, tmp_path / "w.pt", {"note": "test"})
    back = load_model(p)
    x = torch.randn(1, 4, 224, 224)
    net.eval()
    torch.testing.assert_close(back(x)[0], net(x)[0])
    with pytest.raises(WeightsError, match="no such weights"):
        load_model(tmp_path / "missing.pt")
    # the JSON ties itself to its weights file and to its own config
    meta = json.loads((tmp_path / "w.json").read_text())
    (tmp_path / "w.json").write_text(json.dumps({**meta, "config": {**meta["config"], "dropout": 0.5}}))
    with pytest.raises(WeightsError, match="its config was edited after training"):
        load_model(p)
    (tmp_path / "w.json").write_text(json.dumps(meta))
    (tmp_path / "w.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(WeightsError, match="is not the weights file its w.json was written for"):
        load_model(p)
    # a JSON of before the hashes: the file itself is checked
    (tmp_path / "w.json").write_text(json.dumps({k: v for k, v in meta.items() if not k.endswith("sha256")}))
    with pytest.raises(WeightsError, match="not a readable state_dict"):
        load_model(p)
    save_model(GRConvNet(GRConvNetConfig(channels=4)), tmp_path / "x.pt")
    (tmp_path / "x.json").write_text(json.dumps({"config": {"channels": 8}}))
    with pytest.raises(WeightsError, match="do not fit"):
        load_model(tmp_path / "x.pt")


def test_continued_training_keeps_its_rounds_and_the_card_shows_them(tmp_path):
    from drake_grasp.niryo.train import continue_rounds as _continue_rounds
    from drake_grasp.niryo.card import write_grconvnet_card

    init = tmp_path / "init.json"
    init.write_text(json.dumps({"command": "drake-grasp train grconvnet --a\n    drake-grasp train grconvnet --b",
                                "history": [{"epoch": "1.1", "loss": 0.5, "val_accuracy": 0.4, "minutes": 3.0}]}))
    extra = {"command": "drake-grasp train grconvnet --c", "best_epoch": 2,
             "history": [{"epoch": 1, "loss": 0.3, "val_accuracy": 0.8, "minutes": 3.0},
                         {"epoch": 2, "loss": 0.2, "val_accuracy": 0.9, "minutes": 6.0}]}
    _continue_rounds(extra, init)
    assert [r["command"] for r in extra["training_rounds"]] == [
        "drake-grasp train grconvnet --a", "drake-grasp train grconvnet --b", "drake-grasp train grconvnet --c"]
    assert [h["epoch"] for h in extra["history"]] == ["1.1", "3.1", "3.2"] and extra["best_epoch"] == "3.2"
    extra.update(image_wise_accuracy=0.95, object_wise_accuracy=0.9, notes=["a caveat"],
                 metrics_by_ground_truth=[{"ground_truth": "older labels", "image_wise_accuracy": 0.8}])
    p = save_model(GRConvNet(GRConvNetConfig(channels=4)), tmp_path / "w.pt", extra)
    card = write_grconvnet_card(p).read_text()
    assert "drake-grasp train grconvnet --c" in card and "| 3.2 | 0.2000 | 0.900 | 6.0 |" in card
    assert "| older labels | 80.0 % | n/a |" in card and "- a caveat" in card and "95.0 %" in card


def test_extra_data_joins_training_only_and_the_card_names_it(tmp_path):
    from drake_grasp.niryo.train import extra_training_data as _extra_training_data
    from drake_grasp.niryo.card import write_grconvnet_card

    write_tiny_cornell(tmp_path / "main", with_meta=True)
    write_tiny_cornell(tmp_path / "more", with_meta=True)
    (tmp_path / "more" / "dataset.json").write_text(json.dumps({"seed": 3, "scenes": 6, "unseen_fraction": 0.15}))
    train_s = []
    added = _extra_training_data([tmp_path / "more"], tmp_path / "main", train_s)
    # the unseen-shape scene (pcd0105) stays out of training
    assert [s.name for s in train_s] == [f"pcd{100 + i:04d}" for i in range(5)]
    assert added == [{"path": str(tmp_path / "more"), "images": 5,
                      "command": f"drake-grasp dataset grconvnet --out {tmp_path / 'more'} --scenes 6 --seed 3"}]
    with pytest.raises(ValueError, match="is --data itself"):
        _extra_training_data([tmp_path / "main"], tmp_path / "main", [])
    with pytest.raises(ValueError, match="given twice"):
        _extra_training_data([tmp_path / "more", tmp_path / "x" / ".." / "more"], tmp_path / "main", [])
    from drake_grasp.niryo.dataset import DatasetError

    (tmp_path / "more" / "dataset.json").write_text(json.dumps({"seed": 3}))
    with pytest.raises(DatasetError, match="dataset.json: no scenes field"):
        _extra_training_data([tmp_path / "more"], tmp_path / "main", [])
    (tmp_path / "more" / "dataset.json").write_text(json.dumps({"seed": 3, "scenes": 6, "unseen_fraction": 0.15}))
    p = save_model(GRConvNet(GRConvNetConfig(channels=4)), tmp_path / "w.pt", {"extra_data": added})
    assert f"--scenes 6 --seed 3   # training only: its 5 seen-shape images" in write_grconvnet_card(p).read_text()


def test_the_card_lists_each_data_folder_once_with_its_latest_command(tmp_path):
    """A continued round that trained on another --data names it among the data commands; a
    training-only folder recorded twice (once before its command named --objects) is one line."""
    from drake_grasp.niryo.card import DATA_COMMAND, write_grconvnet_card

    s5 = "drake-grasp dataset grconvnet --out data/s5 --scenes 800 --seed 5"
    old = {"path": "data/b", "images": 4, "command": "drake-grasp dataset grconvnet --out data/b --scenes 4 --seed 7"}
    new = dict(old, command=old["command"] + " --objects a b")
    rounds = [{"command": "drake-grasp train grconvnet --data data/grconvnet"},
              {"command": "drake-grasp train grconvnet --data data/s5 --extra-data data/b", "data_command": s5, "extra_data": [old]},
              {"command": "drake-grasp train grconvnet --data data/s5 --extra-data data/b", "data_command": s5, "extra_data": [new]}]
    p = save_model(GRConvNet(GRConvNetConfig(channels=4)), tmp_path / "w.pt", {"training_rounds": rounds, "extra_data": [new]})
    card = write_grconvnet_card(p).read_text()
    data = card.split("## Data")[1].split("## Training")[0]
    assert data.count(DATA_COMMAND) == 1 and data.count(s5) == 1
    assert data.count("--out data/b ") == 1 and "--seed 7 --objects a b   # training only: its 4" in data
    # a model trained once on another folder names that folder, not the default's
    q = save_model(GRConvNet(GRConvNetConfig(channels=4)), tmp_path / "q.pt", {"data_command": s5})
    assert s5 in write_grconvnet_card(q).read_text() and DATA_COMMAND not in write_grconvnet_card(q).read_text()


def test_stop_after_repeats_a_run_that_a_minutes_budget_stopped(tmp_path, monkeypatch, capsys, request):
    """--max-minutes stops where the machine's speed puts it; --stop-after K ends the same schedule
    after epoch K on any machine: the same weights and losses as the budgeted run that stopped
    there, and not those of a K-epoch schedule. A K outside the schedule is one line, before any data."""
    import itertools
    import types

    from drake_grasp.cli.app import main
    from drake_grasp.core import training as core_training
    from drake_grasp.niryo import train as T

    write_tiny_cornell(tmp_path / "d", with_meta=False)
    p = [T.prepare(s) for s in find_samples(tmp_path / "d")]
    cfg, quiet = GRConvNetConfig(channels=4), (lambda m: None)
    kw = dict(batch_size=2, lr=1e-2, seed=3, log=quiet, bf16=False)
    threads = torch.get_num_threads()
    request.addfinalizer(lambda: torch.set_num_threads(threads))
    torch.set_num_threads(1)  # the runs compared to the bit
    clock = itertools.count(0.0, 60.0)  # every reading a minute later: a machine too slow for the budget
    fake = types.SimpleNamespace(perf_counter=lambda: next(clock))
    monkeypatch.setattr(T, "time", fake)  # the validation's inference times
    monkeypatch.setattr(core_training, "time", fake)  # the epochs' (core.training.EpochLoop)
    budget, ib = T.train(p[:4], p[4:], cfg, epochs=3, max_minutes=12.0, **kw)
    monkeypatch.undo()
    k = len(ib["history"])
    assert k == 2  # the budget stopped it after epoch 2 of 3
    stopped, istop = T.train(p[:4], p[4:], cfg, epochs=3, stop_after=k, **kw)
    _, ishort = T.train(p[:4], p[4:], cfg, epochs=k, **kw)
    losses = lambda info: [h["loss"] for h in info["history"]]  # noqa: E731
    assert losses(istop) == losses(ib)
    assert all(torch.equal(a, b) for a, b in zip(budget.state_dict().values(), stopped.state_dict().values()))
    assert losses(ishort)[0] == losses(ib)[0] and losses(ishort)[1] != losses(ib)[1]  # a 2-epoch schedule's own rate
    with pytest.raises(ValueError, match=r"--stop-after 4: must be an epoch of the schedule, 1 to --epochs 3"):
        T.train(p[:4], p[4:], cfg, epochs=3, stop_after=4, **kw)
    capsys.readouterr()
    assert main(["train", "grconvnet", "--data", str(tmp_path / "none"), "--epochs", "3", "--stop-after", "4",
                 "--out", str(tmp_path / "w.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --stop-after 4: must be an epoch of the schedule, 1 to --epochs 3"]
    assert not (tmp_path / "w.pt").exists()


def test_bfloat16_training_on_a_cpu_without_avx512_gets_one_line_saying_fp32_is_faster():
    from drake_grasp.niryo.train import slow_bf16_note

    note = slow_bf16_note(True, "AVX2")
    assert note and "AVX2" in note and "--fp32" in note and "\n" not in note
    assert slow_bf16_note(True, "AVX512") is None  # a CPU where bfloat16 is the faster choice
    assert slow_bf16_note(False, "AVX2") is None  # --fp32 given: nothing to say
    assert slow_bf16_note(True) in (None, slow_bf16_note(True, torch.backends.cpu.get_cpu_capability()))


def test_a_run_stopped_by_signals_and_resumed_ends_as_one_never_stopped(tmp_path, monkeypatch, capsys, request):
    """SIGTERM mid-epoch, then SIGINT on an epoch's last step, then SIGINT in the last epoch's
    validation: each stop writes the checkpoint and says where; each resume goes on from it, and
    the last weights, losses and history equal an uninterrupted run's to the bit (same machine,
    torch and threads). A checkpoint of another run, or none, is one line."""
    import os
    import signal

    from drake_grasp.core.store import Interrupted
    from drake_grasp.niryo import train as T

    write_tiny_cornell(tmp_path / "d", with_meta=False)
    p = [T.prepare(s) for s in find_samples(tmp_path / "d")]
    # validation images without ground truth: no best epoch, so the last epoch's weights come back
    val = [T.Prepared(x.rgb, x.depth, [], x.name) for x in p[4:]]
    cfg, quiet = GRConvNetConfig(channels=4), (lambda m: None)
    kw = dict(epochs=3, batch_size=1, lr=1e-2, seed=3, log=quiet, bf16=False)
    threads = torch.get_num_threads()
    request.addfinalizer(lambda: torch.set_num_threads(threads))
    torch.set_num_threads(1)  # the runs compared to the bit
    whole, iwhole = T.train(p[:4], val, cfg, **kw)
    assert iwhole["best_epoch"] is None and len(iwhole["history"]) == 3

    ckpt = tmp_path / "w.pt.resume"
    real_example, calls = T.example, []

    def signalling(at, sig):
        def example(*a, **k):
            calls.append(1)
            if len(calls) == at:
                os.kill(os.getpid(), sig)  # arrives inside the step: the step finishes, then the run stops
            return real_example(*a, **k)
        return example

    # epoch 2, its second image (validation calls example too: 4 + 2 a epoch); a save every step
    monkeypatch.setattr(T, "example", signalling(8, signal.SIGTERM))
    with pytest.raises(Interrupted, match=r"interrupted \(SIGTERM\): epoch 2 of 3, 2 of 4 images done, saved in .*w\.pt\.resume; "
                                          r"the same command with --resume goes on from there"):
        T.train(p[:4], val, cfg, checkpoint=ckpt, checkpoint_minutes=0.0, **kw)
    assert "SIGTERM: stopping after this step, writing the checkpoint" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"--stop-after 1: the checkpoint .*w\.pt\.resume is past it \(epoch 2, 2 images done\)"):
        T.train(p[:4], val, cfg, checkpoint=ckpt, resume=True, stop_after=1, **kw)
    # the first checkpoints (round 9's first sitting) had no format, environment or finished keys
    first = torch.load(ckpt, weights_only=True)
    torch.save({k: v for k, v in first.items() if k not in ("format", "environment", "finished")}, ckpt)
    lines = []
    for at, sig, where in ((2, signal.SIGINT, r"epoch 3 of 3, 0 of 4 images done"),  # the last image of epoch 2
                           (6, signal.SIGINT, r"the training is finished and saved in .*; the same command with "
                                              r"--resume goes on to the held-out evaluation")):  # epoch 3's validation
        calls.clear()
        monkeypatch.setattr(T, "example", signalling(at, sig))
        with pytest.raises(Interrupted, match=r"\(SIGINT\): " + where):
            T.train(p[:4], val, cfg, checkpoint=ckpt, resume=True, **dict(kw, log=lines.append))
    assert sum("the checkpoint does not say what the last sitting ran on" in m for m in lines) == 1
    monkeypatch.setattr(T, "example", real_example)
    resumed, iresumed = T.train(p[:4], val, cfg, checkpoint=ckpt, resume=True, **kw)
    assert all(torch.equal(a, b) for a, b in zip(whole.state_dict().values(), resumed.state_dict().values()))
    assert [(h["epoch"], h["loss"]) for h in iresumed["history"]] == [(h["epoch"], h["loss"]) for h in iwhole["history"]]
    assert [(r["epoch"], r["image"]) for r in iresumed["resumed"]] == [(2, 2), (3, 0), (4, 0)]
    assert iresumed["environment"] is None  # the first sitting's: its checkpoint did not record it
    assert iresumed["resumed"][0]["environment"] == iresumed["resumed"][-1]["environment"] == {
        "threads": 1, "torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability()}
    assert all(v.is_contiguous() for v in resumed.state_dict().values())  # as load_model gives weights

    # another run's checkpoint (another learning rate) is refused, naming what differs
    with pytest.raises(ValueError, match=r"w\.pt\.resume is another run's checkpoint \(checkpoint -> this command: "
                                         r"lr: 0\.01 -> 0\.02\); give its command, or start again with --force"):
        T.train(p[:4], val, cfg, checkpoint=ckpt, resume=True, **dict(kw, lr=2e-2))
    # another thread count goes on, saying so
    lines = []
    torch.set_num_threads(2)
    T.train(p[:4], val, cfg, checkpoint=ckpt, resume=True, **dict(kw, log=lines.append))
    assert any("this one on {'threads': 2" in m and "up to rounding, not to the bit" in m for m in lines)


def test_train_grconvnet_stops_and_resumes_through_the_command_line(tmp_path, monkeypatch, capsys, request):
    """The command: SIGINT mid-run is exit 130 and one line; a leftover checkpoint is neither
    resumed nor replaced without a flag; --resume of another run, of none, or past --stop-after
    is one line; the resumed run writes the weights an unstopped one writes and removes the
    checkpoint."""
    import os
    import signal

    from drake_grasp.cli.app import main
    from drake_grasp.niryo import train as T

    write_tiny_cornell(tmp_path / "d", with_meta=False)
    threads = torch.get_num_threads()
    request.addfinalizer(lambda: torch.set_num_threads(threads))
    out, ckpt = tmp_path / "w.pt", tmp_path / "w.pt.resume"
    args = ["train", "grconvnet", "--data", str(tmp_path / "d"), "--channels", "4", "--epochs", "2",
            "--batch-size", "2", "--threads", "1", "--fp32"]
    assert main(args + ["--out", str(tmp_path / "whole.pt")]) == 0
    real_example, calls = T.example, []

    def example(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return real_example(*a, **k)

    monkeypatch.setattr(T, "example", example)
    capsys.readouterr()
    assert main(args + ["--out", str(out)]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("interrupted (SIGINT): epoch 1 of 2, 2 of ") and ckpt.exists()
    monkeypatch.setattr(T, "example", real_example)
    assert main(args + ["--out", str(out)]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"error: --out {out}: {ckpt} holds an interrupted run of it; --resume goes on from there, "
        "--force starts again and replaces it"]
    for extra, want in ((["--lr", "0.5"], "is another run's checkpoint (checkpoint -> this command: lr: 0.001 -> 0.5)"),
                        (["--resume", "--force"], "--resume goes on from the checkpoint that --force would discard")):
        assert main(args + ["--out", str(out), "--resume", *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and want in err[0], err
    assert main(args + ["--out", str(out), "--resume"]) == 0
    assert not ckpt.exists() and out.exists()
    assert all(torch.equal(a, b) for a, b in zip(torch.load(out).values(), torch.load(tmp_path / "whole.pt").values()))
    meta = json.loads(out.with_suffix(".json").read_text())
    assert "--resume" not in meta["command"] and meta["precision"] == "float32" and meta["resumed"][0]["epoch"] == 1
    capsys.readouterr()
    assert main(args + ["--out", str(out), "--resume"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"error: --resume: {ckpt}: no such checkpoint (it is written while a run trains and removed when it finishes)"]
    assert main(args + ["--out", str(out), "--init", str(out), "--force"]) == 2
    assert "is --out too" in capsys.readouterr().err


def _targets_rectangle_by_rectangle(rects, config):
    """grasp_targets as first written: each rectangle's central third drawn into the four maps in
    turn (the rule of its docstring), kept here as the reference the fast version must equal."""
    s = config.size
    maps = np.zeros((4, s, s), np.float32)
    for r in sorted(rects, key=lambda r: -abs(r.angle)):
        core = np.round(GraspRectangle(r.x, r.y, r.angle, r.width / 3.0, r.jaw).corners()).astype(np.int32)
        for m, v in zip(maps, (1.0, math.cos(2 * r.angle), math.sin(2 * r.angle), min(r.width / config.width_norm, 1.0))):
            cv2.fillConvexPoly(m, core, v)
    return maps


def test_the_array_versions_of_the_rectangle_steps_equal_the_per_rectangle_ones():
    """transform_rects and grasp_targets work on a whole image's rectangles at once (training
    prepares and augments a thousand per image): the same rectangles and the same target maps,
    to the bit, as one rectangle at a time, overlaps and the image border included."""
    from drake_grasp.niryo.preprocess import transform_rects

    rng = np.random.default_rng(11)
    cfg = GRConvNetConfig(channels=4)
    rects = [GraspRectangle(*rng.uniform([-20, -20, -1.6, 4, 2], [250, 250, 1.6, 120, 40])) for _ in range(800)]
    for k in range(5):
        M = crop_transform(rng.uniform(50, 300, 2), 224, float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(0.7, 1.0)))
        moved = transform_rects(rects, M)
        assert moved == [transform_rect(r, M) for r in rects]
        inside = [r for r in moved if 0 <= r.x < 224 and 0 <= r.y < 224][: 50 * (k + 1)]
        want = _targets_rectangle_by_rectangle(inside, cfg)
        got = grasp_targets(inside, cfg)
        assert got.dtype == want.dtype and np.array_equal(got, want) and want[0].any()
    assert transform_rects([], crop_transform((10, 10))) == []
    assert np.array_equal(grasp_targets([], cfg), np.zeros((4, 224, 224), np.float32))


def test_the_card_says_each_rounds_precision_and_where_the_last_round_was_resumed(tmp_path):
    from drake_grasp.niryo.card import write_grconvnet_card

    rounds = [{"command": "drake-grasp train grconvnet --data a"}, {"command": "drake-grasp train grconvnet --data a --fp32"}]
    p = save_model(GRConvNet(GRConvNetConfig(channels=4)), tmp_path / "w.pt",
                   {"training_rounds": rounds, "resumed": [{"epoch": 2, "image": 304, "minutes": 80.0}]})
    card = write_grconvnet_card(p).read_text()
    assert ("batch 8, bfloat16 autocast (round 1), float32 (round 2) on the CPU" in card
            and "trained in 2 sittings, resumed from its checkpoint at epoch 2, image 304" in card)
    q = save_model(GRConvNet(GRConvNetConfig(channels=4)), tmp_path / "q.pt", {"command": "drake-grasp train grconvnet --fp32"})
    card = write_grconvnet_card(q).read_text()
    assert "batch 8, float32 on the CPU" in card and "sittings" not in card


def test_eval_grconvnet_scores_both_metrics_with_progress_and_json(tmp_path, capsys):
    from drake_grasp.cli.app import main

    write_tiny_cornell(tmp_path / "d", with_meta=True)
    torch.manual_seed(0)
    w = save_model(GRConvNet(GRConvNetConfig(channels=4)), tmp_path / "w.pt")
    assert main(["eval", "grconvnet", "--data", str(tmp_path / "d"), "--weights", str(w), "--all",
                 "--metric", "both", "--json", "--threads", "1"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out.strip().splitlines()[-1])
    assert out["images"] == 5 and out["object_wise_images"] == 1 and out["reference"]["images"] == 5
    for label, n in (("image-wise, exact metric", 5), ("object-wise, exact metric", 1),
                     ("image-wise, reference metric", 5), ("object-wise, reference metric", 1)):
        assert f"{label}: {n}/{n} images\n" in cap.err


def test_the_card_of_hold_labelled_training_says_its_labels_held():
    """A --holds folder's labels are the grasps that held, and the card and the round's line say
    so, naming the tables; a folder without hold tables keeps the clearance-only sentence."""
    from drake_grasp.niryo.card import GROUND_TRUTH, ground_truth_of

    holds = {"dir": "results/holds", "tables": 278, "sha256": "e1c8b8fea4965"}
    text = ground_truth_of({"seed": 0, "scenes": 3500, "holds": holds})
    assert text.startswith(GROUND_TRUTH) and "did not hold" in text and "results/holds, 278 tables, SHA-256 e1c8b8fe" in text
    assert ground_truth_of({"seed": 0, "scenes": 3500}) == ground_truth_of(None) == GROUND_TRUTH


def test_a_continued_round_records_the_labels_of_its_own_data(tmp_path):
    from drake_grasp.niryo.train import continue_rounds

    (tmp_path / "init.json").write_text(json.dumps({"training_rounds": [{"command": "first", "labels": "labels: old"}]}))
    extra = {"command": "second", "history": [{"epoch": 1}], "best_epoch": 1, "ground_truth": "grasps that held"}
    continue_rounds(extra, tmp_path / "init.json")
    assert [r["labels"] for r in extra["training_rounds"]] == ["labels: old", "labels: grasps that held"]
