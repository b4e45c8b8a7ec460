"""The training run behind `drake-grasp train visuomotor` / `eval visuomotor`: data, the cost-to-go
network, its held-out scores, the weights and their model card."""

from __future__ import annotations

from pathlib import Path

from drake_grasp.core.training import check_stop_after
from drake_grasp.visuomotor.card import write_costtogo_card
from drake_grasp.visuomotor.cost import METRIC_VERSION
from drake_grasp.visuomotor.costtogo import CostToGoConfig, evaluate, load_model, save_model, train, training_device
from drake_grasp.visuomotor.dataset import load, read_collection


def train_and_save(data, out, config: CostToGoConfig, *, extra_data=(), init_path=None, epochs: int, batch_size: int,
                   lr: float, seed: int, max_minutes: float | None, device: str, command: str = "",
                   stop_after: int | None = None) -> dict:
    """Trains on `data` (and the training images of each `extra_data` folder), scores the held-out
    images (seen and unseen shapes), writes `out` with its JSON and model card; returns the
    metadata saved (with `card`). Bad folders, devices or weights raise ValueError / WeightsError
    before any training."""
    training_device(device)  # before the data is loaded
    check_stop_after(stop_after, epochs)
    dirs = [str(Path(d).resolve()) for d in [data, *extra_data]]
    if len(set(dirs)) < len(dirs):
        raise ValueError("a data folder is given twice (--data / --extra-data): its images would count twice")
    train_set = load(data)
    extra_sets = [load(d) for d in extra_data]
    init = load_model(init_path) if init_path else None
    model, info = train(train_set, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, max_minutes=max_minutes,
                        config=config, extra=extra_sets, init=init, device=device, stop_after=stop_after)
    img = evaluate(model, train_set.subset(train_set.test & ~train_set.unseen))
    obj = evaluate(model, train_set.subset(train_set.unseen))
    # how each folder was made (its command, hold tables, ...), kept with the weights: the card is
    # written from them, so it can be rewritten where the data is gone
    meta = {"data": str(data), "data_collection": read_collection(Path(data) / "collection.json"),
            "images": len(train_set), "metric_version": METRIC_VERSION,
            "seed": seed, "lr": lr, "batch_size": batch_size,
            "epochs": epochs, "image_wise": img, "object_wise": obj,
            "best_epoch": info["best_epoch"], "history": info["history"], "device": info["device"],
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
    return {**meta, "card": str(write_costtogo_card(out))}


def evaluate_weights(weights, data) -> tuple[dict, dict]:
    """(seen shapes, unseen shapes) held-out L1 of `weights` on a `dataset visuomotor` folder."""
    model = load_model(weights)
    d = load(data)
    return evaluate(model, d.subset(d.test & ~d.unseen)), evaluate(model, d.subset(d.unseen))
