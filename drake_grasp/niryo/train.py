"""Training and evaluation of GR-ConvNet on Cornell-format data (ours or a user's Cornell copy).

Training augments with a random rotation and zoom about the crop centre; evaluation never
augments. The Cornell metric: the top-ranked prediction is correct when IoU > 0.25 with a
ground-truth rectangle within 30 degrees. Image-wise = held-out images of seen shapes,
object-wise = scenes made only of shapes never seen in training.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from drake_grasp.core.training import check_stop_after, checkpoint_path, progress_line
from drake_grasp.niryo.card import GROUND_TRUTH, ground_truth_of, write_grconvnet_card
from drake_grasp.niryo.dataset import data_command, dataset_info, find_samples, image_wise_split, object_wise_split
from drake_grasp.niryo.grconvnet import GRConvNet, GRConvNetConfig, check_quality_target, count_parameters, load_model, save_model
from drake_grasp.niryo.rectangles import DEFAULT_RANKING, cornell_correct
from drake_grasp.niryo.reference_metric import evaluate_reference
from drake_grasp.niryo.runtime import InferenceConfig, runtime_model
from drake_grasp.niryo.preprocess import crop_transform, decode, grasp_targets, network_input, transform_rects

REGION = 336  # pixels kept around each crop centre, enough for rotation and zoom-out


@dataclass
class Prepared:
    rgb: np.ndarray  # (REGION, REGION, 3) uint8
    depth: np.ndarray  # (REGION, REGION) float32
    rects: list  # positives in region pixels
    name: str


def prepare(sample) -> Prepared:
    rgb, depth, rects = sample.load()
    M = crop_transform(sample.center_px(rgb.shape), REGION)
    r = cv2.warpAffine(rgb, M, (REGION, REGION), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    d = cv2.warpAffine(depth, M, (REGION, REGION), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return Prepared(r, d, transform_rects(rects, M), sample.name)


def example(p: Prepared, config: GRConvNetConfig, rotation: float = 0.0, zoom: float = 1.0):
    """(input, targets, rectangles in input pixels) for one prepared sample."""
    M = crop_transform((REGION / 2, REGION / 2), config.size, rotation, zoom)
    x = network_input(p.rgb, p.depth, M, config)
    s = config.size
    rects = [r for r in transform_rects(p.rects, M) if 0 <= r.x < s and 0 <= r.y < s]
    return x, grasp_targets(rects, config), rects


def slow_bf16_note(bf16: bool, capability: str | None = None) -> str | None:
    """One line for a trainer about to use bfloat16 autocast on an x86 CPU without AVX-512, where
    torch runs GR-ConvNet's transposed convolutions in bfloat16 on its slow generic path (measured
    192 s against 8.1 s in float32 for one step of 8 images: docs/studies/grconvnet_training.md,
    round 9); None where autocast is off or the CPU has AVX-512. `capability`: as
    torch.backends.cpu.get_cpu_capability() (read when None)."""
    if not bf16:
        return None
    if capability is None:
        import torch

        capability = torch.backends.cpu.get_cpu_capability()
    if capability not in ("AVX2", "NO AVX"):
        return None
    return (f"train: note: this CPU has {capability} and no AVX-512, where bfloat16 autocast trains GR-ConvNet "
            "about 24x slower than float32 (docs/studies/grconvnet_training.md); --fp32 is faster here, "
            "with float32 numerics")


def evaluate(model: GRConvNet, prepared, config: GRConvNetConfig | None = None,
             progress: tuple[str, int] | None = None, ranking: str = DEFAULT_RANKING) -> dict:
    """The exact Cornell metric over `prepared` (Prepared samples: a list or any iterable, e.g.
    prepared as they are read) with the decoder's `ranking` (niryo.rectangles.RANKINGS).
    progress: (label, count) for a progress line on stderr."""
    config = config or model.config
    model.eval()
    correct = images = skipped = 0
    times = []
    with torch.no_grad():
        for k, p in enumerate(prepared, 1):
            if progress:
                progress_line(progress[0], k - 1, progress[1])
            x, _, rects = example(p, config)
            if not rects:
                skipped += 1
                continue
            t0 = time.perf_counter()
            out = model(torch.from_numpy(x)[None])
            times.append((time.perf_counter() - t0) * 1000)
            pred, _ = decode(out, config, n=1, ranking=ranking)
            images += 1
            correct += bool(pred) and cornell_correct(pred[0], rects)
    if progress:
        progress_line(progress[0], progress[1], progress[1])
    return {"accuracy": correct / images if images else None, "images": images, "correct": correct,
            "skipped_no_ground_truth": skipped, "mean_inference_ms": float(np.mean(times)) if times else None}


def _digest(names) -> str:
    import hashlib

    names = list(names)
    return f"{len(names)} images, sha256 " + hashlib.sha256("\n".join(names).encode()).hexdigest()[:16]


def _weights_digest(model: GRConvNet | None) -> str | None:
    if model is None:
        return None
    import hashlib

    h = hashlib.sha256()
    for k, v in model.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def training_run(config: GRConvNetConfig, *, epochs: int, batch_size: int, lr: float, seed: int, bf16: bool,
                 train_names, val_names, init: GRConvNet | None = None, data: dict | None = None,
                 quality_target: str = "grasp") -> dict:
    """What decides a training run's weights, as its checkpoint records it: a --resume whose run
    differs in any of it is refused (core.training.load_checkpoint). quality_target is recorded
    only when it is not the default (checkpoints written before it still resume)."""
    run = {"config": asdict(config), "epochs": epochs, "batch_size": batch_size, "lr": lr, "seed": seed,
           "bf16": bf16, "memory_format": "channels_last", "train_images": _digest(train_names),
           "val_images": _digest(val_names), "init_weights": _weights_digest(init), "data": data or {}}
    if quality_target != "grasp":
        run["quality_target"] = quality_target
    return run


def train(
    train_set: list[Prepared],
    val_set: list[Prepared],
    config: GRConvNetConfig,
    epochs: int = 20,
    batch_size: int = 8,
    lr: float = 1e-3,
    seed: int = 0,
    max_minutes: float | None = None,
    out_path=None,
    log=print,
    bf16: bool = True,
    init: GRConvNet | None = None,
    stop_after: int | None = None,
    checkpoint=None,
    resume: bool = False,
    checkpoint_minutes: float = 10.0,
    data: dict | None = None,
    quality_target: str = "grasp",
) -> tuple[GRConvNet, dict]:
    """bf16: autocast the forward pass to bfloat16 (about 3x faster on CPUs with AVX-512, 24x
    slower on those without: slow_bf16_note); weights, optimiser and evaluation stay float32. The
    network trains in channels-last layout (0.82x the step time in float32 on an AVX2 CPU:
    docs/studies/timings.md) and is returned in the default one. init: continue from these weights
    (same config). stop_after: end after that epoch of the `epochs`-long schedule
    (core.training.check_stop_after).

    checkpoint, resume, checkpoint_minutes: the run's checkpoint file, written every
    `checkpoint_minutes`, after each epoch and on SIGINT/SIGTERM, and whether to go on from it
    (core.training.EpochLoop, the loop both trainers run: a resumed run ends with an unstopped
    one's weights and history). The finished training is saved too, so a stop during the held-out
    evaluation that follows loses no epoch. data: what else identifies the run (its folders),
    recorded in the checkpoint. quality_target: the quality map's target (niryo.grconvnet
    QUALITY_TARGETS: "grasp", the published one, "angle_correct" or "ranked")."""
    from drake_grasp.core.training import EpochLoop

    check_stop_after(stop_after, epochs)
    check_quality_target(quality_target)
    run = training_run(config, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, bf16=bf16,
                       train_names=[p.name for p in train_set], val_names=[p.name for p in val_set], init=init,
                       data=data, quality_target=quality_target)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = GRConvNet(config)
    if init is not None:
        model.load_state_dict(init.state_dict())
    model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(epochs, 1))
    loop = EpochLoop(model=model, optimizer=opt, scheduler=sched, rng=rng, run=run, checkpoint=checkpoint,
                     epochs=epochs, examples=len(train_set), batch_size=batch_size, best={"accuracy": -1.0}, log=log,
                     stop_after=stop_after, max_minutes=max_minutes, checkpoint_minutes=checkpoint_minutes,
                     position_key="image", progress=lambda losses: f"loss {np.mean(losses):.4f}")
    log(f"GR-ConvNet C={config.channels} {config.modality}: {count_parameters(model):,} parameters; "
        f"{len(train_set)} training images, {len(val_set)} validation")
    if resume:
        loop.resume(EpochLoop.load(checkpoint, run, position_key="image"))

    def step(epoch, indices):
        xs, ts = [], []
        for i in indices.tolist():
            x, t, _ = example(train_set[i], config, rotation=float(rng.uniform(-math.pi, math.pi)),
                              zoom=float(rng.uniform(0.7, 1.0)))
            xs.append(x)
            ts.append(t)
        x = torch.from_numpy(np.stack(xs)).contiguous(memory_format=torch.channels_last)
        t = torch.from_numpy(np.stack(ts))
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = model.loss(x, [t[:, k : k + 1] for k in range(4)], quality_target=quality_target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        return loss.item()  # float(loss) warns about requires_grad; the same value

    def record(epoch, losses, val, minutes):
        loop.history.append({"epoch": epoch, "loss": float(np.mean(losses)), "val_accuracy": val["accuracy"],
                             "minutes": minutes})
        acc = "n/a" if val["accuracy"] is None else f"{val['accuracy']:.3f}"
        log(f"epoch {epoch}: loss {np.mean(losses):.4f}, validation accuracy {acc} ({val['images']} images), "
            f"{minutes:.1f} min")
        if val["accuracy"] is not None and val["accuracy"] > loop.best["accuracy"]:
            loop.best = {"accuracy": val["accuracy"], "epoch": epoch,
                         "state": {k: v.clone() for k, v in model.state_dict().items()}}
            if out_path:
                save_model(model, out_path, {"epoch": epoch, "validation_accuracy": val["accuracy"]})

    loop.run(step, lambda: evaluate(model, val_set, config), record)
    best, history, env, resumed = loop.best, loop.history, loop.environment, loop.resumed
    if "state" in best:
        model.load_state_dict(best["state"])
    model = model.to(memory_format=torch.contiguous_format)  # as load_model gives it: the same scores
    model.eval()
    return model, {"history": history, "best_epoch": best.get("epoch"), "best_val_accuracy": best["accuracy"],
                   "config": asdict(config), "train_images": len(train_set), "val_images": len(val_set),
                   "environment": env, **({"resumed": resumed} if resumed else {})}


# ---- the training run behind `drake-grasp train grconvnet` / `eval grconvnet` -------------------
def grconvnet_sets(data, seed: int, val_fraction: float):
    """(training, image-wise test, object-wise test) samples of a Cornell-format folder: an
    image-wise split of every sample, and the held-out (unseen) shapes where the folder has them."""
    samples = find_samples(data)
    train_s, test_s = image_wise_split(samples, val_fraction, seed)
    try:
        _, unseen = object_wise_split(samples)
    except ValueError:
        unseen = []
    return train_s, test_s, unseen


def extra_training_data(folders, data, train_s) -> list[dict]:
    """Appends the seen-shape scenes of each --extra-data folder to train_s (training only: the
    held-out and validation images stay those of --data, so rounds stay comparable and no image the
    model trained on becomes test data). Returns what was added, for the weights' metadata."""
    added, seen_folders = [], set()
    for folder in folders or []:
        if Path(folder).resolve() == Path(data).resolve():
            raise ValueError(f"{folder} is --data itself; its held-out images would be trained on")
        if Path(folder).resolve() in seen_folders:
            raise ValueError(f"--extra-data {folder} is given twice; its images would count twice")
        seen_folders.add(Path(folder).resolve())
        seen = [s for s in find_samples(folder) if s.meta.get("split", "seen") == "seen"]
        train_s.extend(seen)
        added.append({"path": str(folder), "images": len(seen), "command": data_command(folder)})
    return added


def continue_rounds(extra: dict, init_json: Path) -> None:
    """Training continued from --init weights: their rounds and history come first, this run is
    the next round (epochs numbered round.epoch)."""
    prev = json.loads(init_json.read_text()) if init_json.exists() else {}
    rounds = prev.get("training_rounds") or [{"command": c.strip()} for c in prev.get("command", "").split("\n") if c.strip()]
    r = len(rounds) + 1
    hist = [dict(h, epoch=f"{r}.{h['epoch']}") for h in extra["history"]]
    extra["history"] = prev.get("history", []) + hist
    extra["best_epoch"] = f"{r}.{extra['best_epoch']}"
    extra["epochs_run"] = len(extra["history"])
    extra["training_rounds"] = rounds + [{"command": extra["command"],
                                          "labels": f"labels: {extra.get('ground_truth', GROUND_TRUTH)}",
                                          **({"precision": extra["precision"]} if "precision" in extra else {}),
                                          "data_command": extra.get("data_command"),
                                          "extra_data": extra.get("extra_data", [])}]


def train_and_save(data, out, config: GRConvNetConfig, *, epochs: int, batch_size: int, lr: float, seed: int,
                   val_fraction: float, max_minutes: float | None, bf16: bool, init_path=None, extra_data=(),
                   command: str = "", log=print, stop_after: int | None = None, resume: bool = False,
                   quality_target: str = "grasp") -> dict:
    """The whole run: splits, a validation slice of the training images for model selection (never
    the held-out test set), training, held-out scores, the weights and their model card. Returns the
    metadata saved beside the weights (with `card`). While it trains, its checkpoint is
    checkpoint_path(out); resume: go on from it (checked against this run before any image is
    read); the finished run removes it."""
    check_stop_after(stop_after, epochs)  # before the data is read
    check_quality_target(quality_target)
    train_s, test_s, unseen = grconvnet_sets(data, seed, val_fraction)
    init = None
    if init_path:
        init = load_model(init_path)
        config = init.config
    n_val = max(1, len(train_s) // 10)
    val_s, train_s = train_s[:n_val], train_s[n_val:]
    try:
        added = extra_training_data(extra_data, data, train_s)
    except ValueError as e:
        raise ValueError(f"--extra-data: {e}") from None
    folders = {"data": data_command(data) or str(data), "extra_data": [a["command"] or a["path"] for a in added]}
    ckpt = checkpoint_path(out)
    if resume:  # a checkpoint of another run, or none, is one line before the images are read
        from drake_grasp.core.training import load_checkpoint

        load_checkpoint(ckpt, training_run(config, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed,
                                           bf16=bf16, train_names=[s.name for s in train_s],
                                           val_names=[s.name for s in val_s], init=init, data=folders,
                                           quality_target=quality_target))
    note = slow_bf16_note(bf16)  # after the checks: a bad flag or folder is one line alone
    if note:
        print(note, file=sys.stderr, flush=True)
    log(f"preparing {len(train_s)} training, {len(val_s)} validation and {len(test_s)} held-out test images ...")
    train_p = [prepare(s) for s in train_s]
    val_p = [prepare(s) for s in val_s]
    test_p = [prepare(s) for s in test_s]
    model, info = train(train_p, val_p, config, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed,
                        max_minutes=max_minutes, out_path=out, bf16=bf16, init=init, stop_after=stop_after,
                        checkpoint=ckpt, resume=resume, data=folders, quality_target=quality_target)
    res_img = evaluate(model, test_p)
    res_obj = evaluate(model, [prepare(s) for s in unseen]) if unseen else {"accuracy": None, "images": 0}
    extra = {
        "data": str(data),
        "data_command": data_command(data),  # how --data was generated (None: not recorded there)
        "ground_truth": ground_truth_of(dataset_info(data)),  # its labels (from grasps that held, with --holds)
        "extra_data": added,
        "seed": seed,
        "image_wise_accuracy": res_img["accuracy"],
        "image_wise_images": res_img["images"],
        "object_wise_accuracy": res_obj["accuracy"],
        "object_wise_images": res_obj["images"],
        "best_epoch": info["best_epoch"],
        "selection": "best epoch by accuracy on a validation slice (10 %) of the training images",
        "ranking": DEFAULT_RANKING,  # the decoder of the validation and held-out figures
        **({"quality_target": quality_target} if quality_target != "grasp" else {}),
        "epochs_run": len(info["history"]),
        **({"stop_after": stop_after} if stop_after is not None else {}),
        "history": info["history"],
        "precision": "bfloat16 autocast" if bf16 else "float32",
        "environment": info.get("environment"),  # the first sitting's threads, torch, CPU kernels
        **({"resumed": info["resumed"]} if info.get("resumed") else {}),
        "command": command,
    }
    if init is not None:
        continue_rounds(extra, Path(init_path).with_suffix(".json"))
    save_model(model, out, extra)
    card = write_grconvnet_card(out)
    ckpt.unlink(missing_ok=True)  # the run is whole in `out`
    return {**extra, "card": str(card)}


def evaluation_sets(data, *, all_test: bool, seed: int, val_fraction: float) -> tuple[list, list]:
    """(image-wise, object-wise) test samples of a Cornell-format folder: its held-out split
    (grconvnet_sets), or with `all_test` every seen-shape and every unseen-shape scene (a folder
    generated only for testing)."""
    if not all_test:
        _, test_s, unseen = grconvnet_sets(data, seed, val_fraction)
        return test_s, unseen
    samples = find_samples(data)
    return ([s for s in samples if s.meta.get("split", "seen") == "seen"],
            [s for s in samples if s.meta.get("split") == "unseen"])


def evaluate_weights(weights, data, *, all_test: bool, seed: int, val_fraction: float,
                     metric: str = "exact", inference: InferenceConfig | None = None,
                     ranking: str = DEFAULT_RANKING) -> tuple[dict, dict]:
    """(image-wise, object-wise) Cornell scores of `weights` on `data`: its held-out split, or with
    `all_test` every seen-shape scene (a folder generated only for testing). metric "exact": the
    project's (niryo/train.py evaluate); "reference": as the GR-ConvNet reference code scores
    (niryo/reference_metric.py); "both": each score carries the other under "reference".
    inference: how the network runs (niryo/runtime.py; default torch, the reference). ranking: the
    exact metric's decoder ranking (niryo.rectangles.RANKINGS; the reference metric decodes as the
    reference code, by quality)."""
    if metric not in ("exact", "reference", "both"):
        raise ValueError(f"--metric {metric!r}: choose exact, reference or both")
    model = runtime_model(load_model(weights), inference or InferenceConfig(runtime="torch"))
    test_s, unseen = evaluation_sets(data, all_test=all_test, seed=seed, val_fraction=val_fraction)
    def exact(samples, split):  # each image prepared as it is scored: no set held in memory
        return evaluate(model, (prepare(s) for s in samples), progress=(f"{split}, exact metric", len(samples)),
                        ranking=ranking)

    def reference(samples, split):
        return evaluate_reference(model, samples, progress=f"{split}, reference metric")

    none = {"accuracy": None, "images": 0}
    if metric == "reference":
        return reference(test_s, "image-wise"), reference(unseen, "object-wise") if unseen else none
    img = exact(test_s, "image-wise")
    obj = exact(unseen, "object-wise") if unseen else dict(none)
    if metric == "both":
        img["reference"] = reference(test_s, "image-wise")
        obj["reference"] = reference(unseen, "object-wise") if unseen else none
    return img, obj
