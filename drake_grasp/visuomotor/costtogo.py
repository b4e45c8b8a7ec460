"""CostToGoNet: the visuomotor controller's learned cost-to-go (Viereck, ten Pas, Platt).

Two convolutional and two fully connected ("IP") layers. Input: a 64x64 depth image and a grasp
offset (x, y, θ) in the hand frame; output: the predicted distance (metres) from the pose the
offset leads to, to the closest true grasp. Trained with an L1 loss.

The first fully connected layer acts on [image features, offset encoding]; it is split into an
image part and an offset part so the convolutions and the image part run once per image and only
the offsets are batched (`predict(depth, offsets)`).

Offset encoding (`offset_features`, inside the network): u = x / OFFSET_XY, v = y / OFFSET_XY, cos 2θ,
sin 2θ (a parallel-jaw grasp is symmetric under half a turn), and with `offset_frequencies` F > 0
also sin/cos(kπu), sin/cos(kπv), cos/sin(2(k+1)θ) for k = 1..F. With the four terms alone every
hidden unit is a ReLU of a plane in the offset, whose tilt is the same for every image: a cost with
several separate minima (a grasp on each object of a clutter) is hard to draw with such ridges; the
Fourier terms let a unit be a bump at one place in the action box. Tried at F = 8 on the 102,400
images: it trained slower than F = 0 (validation L1 1.41 cm after 4 epochs against 1.13; README), so
the shipped networks use F = 0. Depth encoding: missing pixels (0) become FAR;
(clip(d, NEAR, FAR) - 0.35) / 0.2.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from drake_grasp.core.errors import WeightsError
from drake_grasp.core.training import check_stop_after
from drake_grasp.core.weights import check_pairing, pairing
from drake_grasp.visuomotor.dataset import CostToGoData

NEAR, FAR = 0.05, 0.80
# offset signs (x, y, θ) of the image's symmetric views: as it is, mirrored in u (the hand's x),
# mirrored in v (its y), turned half a turn
SYMMETRY_SIGNS = np.array([[1, 1, 1], [-1, 1, -1], [1, -1, -1], [-1, -1, 1]], np.float32)
OFFSET_XY = 0.05


@dataclass
class CostToGoConfig:
    conv1: int = 32
    conv2: int = 32
    hidden: int = 256
    size: int = 64
    pool2: int = 2  # max-pooling after the second convolution
    offset_frequencies: int = 0  # Fourier terms of the offset encoding (`offset_features`); 0: x, y, cos 2θ, sin 2θ
    # the first layer's offset weights depend on the image (a bilinear term, `CostToGoNet.head`)
    offset_gate: bool = False


def encode_depth(depth) -> np.ndarray:
    d = np.asarray(depth, dtype=np.float32)
    d = np.where(np.isfinite(d) & (d > 0), d, FAR)
    return (np.clip(d, NEAR, FAR) - 0.35) / 0.2


def offset_features(offsets: torch.Tensor, frequencies: int = 0) -> torch.Tensor:
    """Raw offsets (..., 3): x, y (m), θ (rad) -> the network's encoding (..., 4 + 6 * frequencies)."""
    u, v, t = offsets[..., 0] / OFFSET_XY, offsets[..., 1] / OFFSET_XY, offsets[..., 2]
    terms = [u, v, torch.cos(2 * t), torch.sin(2 * t)]
    for k in range(1, frequencies + 1):
        terms += [torch.sin(k * np.pi * u), torch.cos(k * np.pi * u), torch.sin(k * np.pi * v),
                  torch.cos(k * np.pi * v), torch.cos(2 * (k + 1) * t), torch.sin(2 * (k + 1) * t)]
    return torch.stack(terms, -1)


def _plain_max_pool(layer) -> bool:
    """A MaxPool2d of a square int kernel, stride = kernel, no padding, dilation or ceil mode."""
    return (isinstance(layer, nn.MaxPool2d) and isinstance(layer.kernel_size, int)
            and layer.stride in (layer.kernel_size, None) and layer.padding == 0 and layer.dilation == 1
            and not layer.ceil_mode and not layer.return_indices)


def max_pool_exact(x: torch.Tensor, k: int) -> torch.Tensor:
    """F.max_pool2d(x, k) (stride k, floor mode) as elementwise maxima of the k x k strided views:
    a maximum is exact whatever its order, so the result is max_pool2d's to the bit (NaN included:
    both propagate it)."""
    h, w = x.shape[-2] // k * k, x.shape[-1] // k * k
    x = x[..., :h, :w]
    cols = x[..., 0::k]
    for j in range(1, k):
        cols = torch.maximum(cols, x[..., j::k])
    out = cols[..., 0::k, :]
    for i in range(1, k):
        out = torch.maximum(out, cols[..., i::k, :])
    return out


class CostToGoNet(nn.Module):
    def __init__(self, config: CostToGoConfig | None = None):
        super().__init__()
        self.config = config or CostToGoConfig()
        c = self.config
        self.conv = nn.Sequential(
            nn.Conv2d(1, c.conv1, 5), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(c.conv1, c.conv2, 5), nn.ReLU(), nn.MaxPool2d(c.pool2),
        )
        n = c.conv2 * (((c.size - 4) // 2 - 4) // c.pool2) ** 2
        self.fc1_image = nn.Linear(n, c.hidden)
        if c.offset_frequencies < 0:
            raise ValueError(f"offset_frequencies must be >= 0, got {c.offset_frequencies}")
        self.n_enc = 4 + 6 * c.offset_frequencies
        self.fc1_offset = nn.Linear(self.n_enc, c.hidden, bias=False)
        if c.offset_gate:
            # zero at the start: the network begins as the plain one (and can continue from its weights)
            self.fc1_gate = nn.Linear(c.hidden, c.hidden * self.n_enc)
            nn.init.zeros_(self.fc1_gate.weight)
            nn.init.zeros_(self.fc1_gate.bias)
        self.fc2 = nn.Linear(c.hidden, 1)

    def convolutions(self, depth: torch.Tensor) -> torch.Tensor:
        """self.conv(depth); without autograd its max-poolings are taken as the maximum of strided
        views (`max_pool_exact`: the same values to the bit, several times faster than torch's CPU
        max_pool2d on one thread). With autograd (training) the layers run as they are: the
        gradient of a tie differs between the two."""
        if torch.is_grad_enabled():
            return self.conv(depth)
        x = depth
        for layer in self.conv:
            x = max_pool_exact(x, layer.kernel_size) if _plain_max_pool(layer) else layer(x)
        return x

    def image_features(self, depth: torch.Tensor) -> torch.Tensor:
        """(B, 1, 64, 64) encoded depth -> the image part of the first FC layer: (B, hidden), or with
        offset_gate (B, hidden * (1 + offset encoding size)), the bias and the image's offset weights."""
        a = self.fc1_image(self.convolutions(depth).flatten(1))
        if self.config.offset_gate:
            return torch.cat([a, self.fc1_gate(a)], 1)
        return a

    def first_layer(self, features: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        """features (B, ...) from `image_features`, raw offsets (B, K, 3) -> the first fully
        connected layer's pre-activation (B, K, hidden).

        Plain: hidden unit k is relu(a_k(image) + w_k . e(offset)), a ridge whose direction w_k is
        the same for every image (only its place moves). With offset_gate the weights are
        w_k + g_k(image), g linear in the image part a (a low-rank bilinear first layer): each
        image draws its own ridges."""
        enc = offset_features(offsets, self.config.offset_frequencies)
        hidden = self.config.hidden
        pre = features[:, None, :hidden] + self.fc1_offset(enc)
        if self.config.offset_gate:
            g = features[:, hidden:].reshape(len(features), hidden, self.n_enc)
            pre = pre + torch.einsum("bkj,bhj->bkh", enc, g)
        return pre

    def head(self, features: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        """features (B, ...) from `image_features`, raw offsets (B, K, 3) -> predicted cost (B, K), metres."""
        return self.fc2(torch.relu(self.first_layer(features, offsets))).squeeze(-1)

    def forward(self, depth: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        return self.head(self.image_features(depth), offsets)

    @torch.no_grad()
    def predictor(self, depth, symmetric: bool = False):
        """The image part of one raw depth image (64, 64, metres), computed once; returns a function
        offsets (K, 3) -> predicted costs (K,) (a controller scores several batches per image).

        symmetric: the mean prediction over the image's four symmetric views (as it is, mirrored
        in u, mirrored in v, turned half a turn), each with its offsets mapped alike; the true cost
        is the same in all four (a mirror maps x -> -x or y -> -y and θ -> -θ; half a turn of a
        parallel-jaw hand is the same hand), so the mean only averages out the network's error."""
        self.eval()
        d = encode_depth(depth)
        if symmetric:
            views, signs = np.stack([d, d[:, ::-1], d[::-1, :], d[::-1, ::-1]])[:, None], SYMMETRY_SIGNS
        else:
            views, signs = d[None, None], SYMMETRY_SIGNS[:1]
        features = self.image_features(torch.from_numpy(views.copy()))

        def costs(offsets) -> np.ndarray:
            o = np.asarray(offsets, dtype=np.float32)
            enc = torch.from_numpy(np.stack([o * k for k in signs]))
            with torch.no_grad():
                return self.head(features, enc).mean(0).numpy()

        return costs

    def predict(self, depth, offsets, symmetric: bool = False) -> np.ndarray:
        """One raw depth image (64, 64, metres) and K offsets (K, 3) -> predicted costs (K,);
        symmetric as in `predictor`."""
        return self.predictor(depth, symmetric)(offsets)


ENSEMBLE_COMBINES = {"mean": np.mean, "max": np.max}


class CostToGoEnsemble:
    """Several cost networks used as one: the mean (combine="mean") or the largest ("max") of their
    predictions, each over the symmetric views where asked. Offers what the controller uses of a
    CostToGoNet (`predictor`, `predict`)."""

    def __init__(self, models, combine: str = "mean"):
        self.models = list(models)
        if not self.models:
            raise ValueError("an ensemble needs at least one network")
        if combine not in ENSEMBLE_COMBINES:
            raise ValueError(f"ensemble combine {combine!r}: not one of {sorted(ENSEMBLE_COMBINES)}")
        self.combine = combine

    def predictor(self, depth, symmetric: bool = False):
        parts = [m.predictor(depth, symmetric) for m in self.models]
        f = ENSEMBLE_COMBINES[self.combine]
        return lambda offsets: f([p(offsets) for p in parts], axis=0)

    def predict(self, depth, offsets, symmetric: bool = False) -> np.ndarray:
        return self.predictor(depth, symmetric)(offsets)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def save_model(model: CostToGoNet, path, extra: dict | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), path)
    meta = {"architecture": "CostToGoNet", "config": asdict(model.config), **(extra or {}),
            **pairing(path, asdict(model.config))}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2))


def load_model(path) -> CostToGoNet:
    """Weights (state_dict) + config (same name, .json); WeightsError names what is wrong."""
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.exists():
        raise WeightsError(f"{path}: weights file not found (train with `drake-grasp train visuomotor`)")
    try:
        meta = json.loads(meta_path.read_text())
        cfg = CostToGoConfig(**meta["config"])
    except FileNotFoundError:
        raise WeightsError(f"{meta_path}: config file not found next to the weights") from None
    except (ValueError, KeyError, TypeError) as e:
        raise WeightsError(f"{meta_path}: not a CostToGoNet config ({e})") from None
    if meta.get("architecture") != "CostToGoNet":
        raise WeightsError(f"{meta_path}: architecture is {meta.get('architecture')!r}, not 'CostToGoNet'")
    check_pairing(path, meta)
    model = CostToGoNet(cfg)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        model.load_state_dict(state)
    except Exception as e:  # corrupt file, wrong shapes
        raise WeightsError(f"{path}: cannot load CostToGoNet weights ({type(e).__name__}: {e})") from None
    model.eval()
    return model


def training_device(name: str):
    """The torch device `name` names, if this machine has it; ValueError naming the problem if not."""
    try:
        dev = torch.device(name)
    except RuntimeError as e:
        raise ValueError(f"device {name!r}: not a torch device name ({e})") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: torch finds no CUDA device here")
    return dev


def _arrays_digest(d: CostToGoData) -> str:
    """`N images, sha256 ...` of a training or validation set's images, offsets and labels: what a
    checkpoint is checked against (the folders' commands alone would not see a relabelled one)."""
    import hashlib

    h = hashlib.sha256()
    for a in (d.depth, d.offsets, d.cost):
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(np.ascontiguousarray(a).reshape(-1).view(np.uint8))  # the bytes, with no copy of a contiguous array
    return f"{len(d)} images, sha256 " + h.hexdigest()[:16]


def _weights_digest(model: "CostToGoNet | None") -> str | None:
    if model is None:
        return None
    import hashlib

    h = hashlib.sha256()
    for k, v in model.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def training_run(config: CostToGoConfig, *, epochs: int, batch_size: int, lr: float, seed: int, device: str,
                 train_set: CostToGoData, val_set: CostToGoData, init: "CostToGoNet | None" = None,
                 data: dict | None = None) -> dict:
    """What decides a cost-to-go training run's weights, as its checkpoint records it: a --resume
    whose run differs in any of it is refused (core.training.load_checkpoint)."""
    return {"config": asdict(config), "epochs": epochs, "batch_size": batch_size, "lr": lr, "seed": seed,
            "device": str(torch.device(device)), "train_images": _arrays_digest(train_set),
            "val_images": _arrays_digest(val_set), "init_weights": _weights_digest(init), "data": data or {}}


def training_sets(data, extra=()) -> tuple[CostToGoData, CostToGoData]:
    """(training, validation): validation is the last 5 % (by scene) of the training images of
    `data` and of each of `extra`; held-out images (test, unseen) are in neither."""
    trains, vals = [], []
    for d in [data, *extra]:
        t = d.subset(~d.test & ~d.unseen)
        n_val = max(1, len(t) // 20)
        vals.append(t.subset(np.arange(len(t)) >= len(t) - n_val))
        trains.append(t.subset(np.arange(len(t)) < len(t) - n_val))
    return CostToGoData.concat(trains), CostToGoData.concat(vals)


def _initial_model(config: CostToGoConfig | None, init: "CostToGoNet | None") -> "CostToGoNet":
    if init is not None and config is not None and config.offset_gate and not init.config.offset_gate:
        # a plain network continued with the gate added (zero at the start: the same predictions)
        model = CostToGoNet(replace(init.config, offset_gate=True))
        missing, unexpected = model.load_state_dict(init.state_dict(), strict=False)
        if unexpected or any(not k.startswith("fc1_gate.") for k in missing):
            raise ValueError(f"init does not match the gated network: missing {missing}, unexpected {unexpected}")
        return model
    model = CostToGoNet(init.config if init is not None else config)
    if init is not None:
        model.load_state_dict(init.state_dict())
    return model


def train(data, epochs: int = 10, batch_size: int = 256, lr: float = 3e-4, seed: int = 0, max_minutes=None,
          log=print, config: CostToGoConfig | None = None, extra=(), init: "CostToGoNet | None" = None,
          device: str = "cpu", stop_after: int | None = None, checkpoint=None, resume: bool = False,
          checkpoint_minutes: float = 10.0, folders: dict | None = None):
    """L1 regression on (image, offset) -> cost. data: datasets.visuomotor.CostToGoData; `extra`:
    more of them (on-policy data) whose training images are added; `init`: a model to continue
    from (its config is kept); `device`: where the network trains (a torch device name; the
    images stay in host memory, a batch at a time goes over). Returns (model, info), the model on
    the CPU: validation is the last 5 % (by scene) of the training images of `data` and of each
    of `extra` (training_sets); held-out images (test, unseen) are never used. `stop_after`: end
    after that epoch of the `epochs`-long schedule (what a max_minutes budget did, repeated on any
    machine).

    checkpoint, resume, checkpoint_minutes: the run's checkpoint file, written every
    `checkpoint_minutes`, after each epoch and on SIGINT/SIGTERM, and whether to go on from it
    (core.training.EpochLoop, the loop both trainers run: a resumed run ends with an unstopped
    one's weights and history; ValueError where the file is missing, damaged or another run's).
    `folders`: what else identifies the run (how its data folders were made), recorded in the
    checkpoint."""
    from drake_grasp.core.training import EpochLoop

    check_stop_after(stop_after, epochs)
    train_set, val = training_sets(data, extra)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = _initial_model(config, init)
    dev = training_device(device)
    run = training_run(model.config, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, device=device,
                       train_set=train_set, val_set=val, init=init, data=folders) if checkpoint else None
    # a checkpoint of another run, or none, is one line before the images are encoded
    st = EpochLoop.load(checkpoint, run) if resume else None
    model.to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(epochs, 1))
    X = torch.from_numpy(encode_depth(train_set.depth.astype(np.float32)))[:, None]
    O = torch.from_numpy(train_set.offsets.astype(np.float32))
    Y = torch.from_numpy(train_set.cost.astype(np.float32))
    log(f"CostToGoNet: {count_parameters(model):,} parameters; {len(train_set)} training images "
        f"({Y.numel()} pairs), {len(val)} validation")
    loop = EpochLoop(model=model, optimizer=opt, scheduler=sched, rng=rng, run=run, checkpoint=checkpoint,
                     epochs=epochs, examples=len(Y), batch_size=batch_size,
                     best={"l1_m": float("inf"), "state": None, "epoch": None}, log=log, stop_after=stop_after,
                     max_minutes=max_minutes, checkpoint_minutes=checkpoint_minutes, progress_every=20,
                     progress=lambda losses: f"L1 {np.mean(losses) * 100:.2f} cm")
    if st is not None:
        loop.resume(st)

    def step(epoch, i):
        x = X[i].to(dev)
        o = O[i].to(dev)
        if rng.random() < 0.5:  # a mirror image with mirrored offsets has the same costs
            x = torch.flip(x, dims=[3])
            o[..., 0] = -o[..., 0]  # image u is the hand's x
            o[..., 2] = -o[..., 2]  # θ -> -θ
        loss = (model(x, o) - Y[i].to(dev)).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        return loss.item()

    def record(epoch, losses, v, minutes):
        loop.history.append({"epoch": epoch, "train_l1_m": float(np.mean(losses)), "val_l1_m": v["l1_m"],
                             "minutes": minutes})
        shown = "n/a" if v["l1_m"] is None else f"{v['l1_m'] * 100:.2f} cm"
        log(f"epoch {epoch}: train L1 {np.mean(losses) * 100:.2f} cm, validation L1 {shown}, {minutes:.1f} min")
        if v["l1_m"] is not None and v["l1_m"] < loop.best["l1_m"]:  # NaN never is: no best epoch
            loop.best = {"l1_m": v["l1_m"], "state": {k: t.clone() for k, t in model.state_dict().items()},
                         "epoch": epoch}

    loop.run(step, lambda: evaluate(model, val), record)
    best, history, env, resumed = loop.best, loop.history, loop.environment, loop.resumed
    if best["state"] is not None:  # else (no validation L1 to rank by) the last epoch's weights
        model.load_state_dict(best["state"])
    model.to("cpu")
    model.eval()
    return model, {"history": history, "best_epoch": best["epoch"], "best_val_l1_m": best["l1_m"], "device": str(dev),
                   "environment": env, **({"resumed": resumed} if resumed else {})}


@torch.no_grad()
def evaluate(model: CostToGoNet, data) -> dict:
    """Mean L1 error (m) of the predicted cost, and how often the lowest predicted of each image's
    offsets is also within 1 cm of its lowest true cost."""
    model.eval()
    dev = next(model.parameters()).device
    errs, hits = [], []
    for b in range(0, len(data), 512):
        x = torch.from_numpy(encode_depth(data.depth[b : b + 512].astype(np.float32)))[:, None].to(dev)
        o = torch.from_numpy(data.offsets[b : b + 512].astype(np.float32)).to(dev)
        y = data.cost[b : b + 512]
        p = model(x, o).cpu().numpy()
        errs.append(np.abs(p - y).mean(axis=1))
        hits.append(y[np.arange(len(y)), p.argmin(axis=1)] <= y.min(axis=1) + 0.01)
    if not errs:
        return {"l1_m": None, "images": 0}
    return {"l1_m": float(np.concatenate(errs).mean()), "best_offset_within_1cm": float(np.concatenate(hits).mean()),
            "images": len(data)}
