"""The training run behind `drake-grasp train visuomotor` / `eval visuomotor`: data, the cost-to-go
network, its held-out scores, the weights and their model card."""

from __future__ import annotations

from pathlib import Path

from drake_grasp.core.training import check_stop_after, checkpoint_path
from drake_grasp.visuomotor.card import write_costtogo_card
from drake_grasp.visuomotor.cost import METRIC_VERSION
from drake_grasp.visuomotor.costtogo import CostToGoConfig, evaluate, load_model, save_model, train, training_device
from drake_grasp.visuomotor.dataset import load, read_collection


def train_and_save(data, out, config: CostToGoConfig, *, extra_data=(), init_path=None, epochs: int, batch_size: int,
                   lr: float, seed: int, max_minutes: float | None, device: str, command: str = "",
                   stop_after: int | None = None, resume: bool = False, log=print) -> dict:
    """Trains on `data` (and the training images of each `extra_data` folder), scores the held-out
    images (seen and unseen shapes), writes `out` with its JSON and model card; returns the
    metadata saved (with `card`). Bad folders, devices or weights raise ValueError / WeightsError
    before any training. While it trains, its checkpoint is core.training.checkpoint_path(out);
    resume: go on from it (checked against this run before training); the finished run removes it."""
    training_device(device)  # before the data is loaded
    check_stop_after(stop_after, epochs)
    dirs = [str(Path(d).resolve()) for d in [data, *extra_data]]
    if len(set(dirs)) < len(dirs):
        raise ValueError("a data folder is given twice (--data / --extra-data): its images would count twice")
    ckpt = checkpoint_path(out)
    if resume and not ckpt.exists():  # before the data is read (the whole check follows once it is)
        raise ValueError(f"--resume: {ckpt}: no such checkpoint (it is written while a run trains and "
                         "removed when it finishes)")
    train_set = load(data)
    extra_sets = [load(d) for d in extra_data]
    init = load_model(init_path) if init_path else None
    folders = {"data": (read_collection(Path(data) / "collection.json") or {}).get("command") or str(data),
               "extra_data": [(read_collection(Path(d) / "collection.json") or {}).get("command") or str(d)
                              for d in extra_data]}
    model, info = train(train_set, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, max_minutes=max_minutes,
                        config=config, extra=extra_sets, init=init, device=device, stop_after=stop_after,
                        checkpoint=ckpt, resume=resume, folders=folders, log=log)
    img = evaluate(model, train_set.subset(train_set.test & ~train_set.unseen))
    obj = evaluate(model, train_set.subset(train_set.unseen))
    # how each folder was made (its command, hold tables, ...), kept with the weights: the card is
    # written from them, so it can be rewritten where the data is gone
    meta = {"data": str(data), "data_collection": read_collection(Path(data) / "collection.json"),
            "images": len(train_set), "metric_version": METRIC_VERSION,
            "seed": seed, "lr": lr, "batch_size": batch_size,
            "epochs": epochs, "image_wise": img, "object_wise": obj,
            "best_epoch": info["best_epoch"], "history": info["history"], "device": info["device"],
            "environment": info["environment"],  # the first sitting's threads, torch, CPU kernels
            **({"resumed": info["resumed"]} if info.get("resumed") else {}),
            "command": command}
    if stop_after is not None:
        meta["stop_after"] = stop_after
    if init is not None:
        meta["init"] = str(init_path)
    if extra_sets:
        meta["extra_data"] = [{"data": str(d), "images": len(e), "held_out": evaluate(model, e.subset(e.test)),
                               "collection": read_collection(Path(d) / "collection.json")}
                              for d, e in zip(extra_data, extra_sets)]
    save_model(model, out, meta)
    card = write_costtogo_card(out)
    ckpt.unlink(missing_ok=True)  # the run is whole in `out`
    return {**meta, "card": str(card)}


def evaluate_weights(weights, data) -> tuple[dict, dict]:
    """(seen shapes, unseen shapes) held-out L1 of `weights` on a `dataset visuomotor` folder."""
    model = load_model(weights)
    d = load(data)
    return evaluate(model, d.subset(d.test & ~d.unseen)), evaluate(model, d.subset(d.unseen))
