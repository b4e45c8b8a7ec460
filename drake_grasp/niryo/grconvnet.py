"""GR-ConvNet (Kumra, Joshi, Sahin 2020): a generative residual network mapping an n-channel image
to four pixel-wise maps: grasp quality q, cos 2θ, sin 2θ and jaw width.

Layers as published: conv 9x9 (in -> C), conv 4x4 s2 (C -> 2C), conv 4x4 s2 (2C -> 4C), each with
BN + ReLU; five residual blocks; transposed convs 4x4 s2 (4C -> 2C), 4x4 s2 (2C -> C), 9x9 (C -> C);
four 2x2 heads; dropout before the heads. 1,900,900 parameters for RGB-D at C = 32.

Weights are saved as a state_dict next to a JSON config (`save_model` / `load_model`), never as a
pickled module.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn
import torch.nn.functional as F

from drake_grasp.core.errors import WeightsError  # noqa: F401  (raised by load_model; re-exported)
from drake_grasp.core.weights import check_pairing, pairing


@dataclass
class GRConvNetConfig:
    channels: int = 16  # C
    modality: str = "rgbd"  # "rgbd" (depth then RGB) or "depth"
    dropout: float = 0.1
    size: int = 224
    width_norm: float = 150.0  # width map = width_px / width_norm, in training and inference alike
    depth_scale: float = 0.05  # depth input = clip((d - median) / depth_scale, -1, 1)

    @property
    def in_channels(self) -> int:
        if self.modality not in ("rgbd", "depth"):
            raise ValueError(f"modality must be 'rgbd' or 'depth', not {self.modality!r}")
        return 4 if self.modality == "rgbd" else 1


QUALITY_TARGETS = ("grasp", "angle_correct", "ranked")
# the Gaussian blur (sigma, px) the library decoder (niryo/preprocess.decode) applies to the
# quality and angle maps before it picks peaks, as the reference code's post-processing does; the
# "ranked" term blurs the quality map with it too, so that it ranks the peaks the decoder sees
MAP_BLUR_SIGMA = 2.0
# quality_target "ranked": the peak-ranking term's softmax temperature (quality units) and its
# weight beside the smooth-L1 terms
RANK_TEMPERATURE = 0.05
RANK_WEIGHT = 0.05


def check_quality_target(quality_target: str) -> str:
    if quality_target not in QUALITY_TARGETS:
        raise ValueError(f"quality_target must be one of {QUALITY_TARGETS}, not {quality_target!r}")
    return quality_target


def angle_correct_quality(tq, tc, ts, c, s):
    """The quality target of quality_target "angle_correct": the grasp target (1 on a rectangle's
    core) kept only where the network's own angle there (c, s: its cos 2θ, sin 2θ, not
    differentiated) is within the Cornell metric's 30 degrees of the target angle, i.e. the angle
    between the two (cos 2θ, sin 2θ) vectors is under 60 degrees; 0 elsewhere. The quality map then
    learns where the grasp it would report is right, not only where a grasp is."""
    dot = c * tc + s * ts
    norm = torch.sqrt((c * c + s * s) * (tc * tc + ts * ts)).clamp(min=1e-6)
    return tq * (dot > 0.5 * norm).to(tq.dtype)


def _gaussian_blur(x, sigma: float):
    """x (N, 1, H, W) blurred with a Gaussian of `sigma` px (kernel radius 3 sigma, zero padding),
    differentiably; close to cv2.GaussianBlur's (which reflects at the border) away from it."""
    r = int(math.ceil(3 * sigma))
    t = torch.arange(-r, r + 1, dtype=x.dtype, device=x.device)
    g = torch.exp(-0.5 * (t / sigma) ** 2)
    g = g / g.sum()
    x = F.conv2d(x, g.view(1, 1, 1, -1), padding=(0, r))
    return F.conv2d(x, g.view(1, 1, -1, 1), padding=(r, 0))


def peak_ranking_loss(q, tq, tc, ts, c, s, temperature: float = RANK_TEMPERATURE,
                      sigma: float = MAP_BLUR_SIGMA):
    """The term quality_target "ranked" adds: for each image with a grasp, -log of the share of a
    softmax over the blurred quality map (temperature `temperature`) that falls on the pixels
    where the reported grasp would be right: a rectangle's core where the network's own angle (c,
    s, not differentiated) is within the metric's 30 degrees (angle_correct_quality), or the whole
    core where no pixel's is. At a low temperature the softmax is close to the map's maximum, so
    the term is about the difference between the highest wrong peak and the highest right one:
    what top-1 accuracy judges, which the per-pixel regression does not. Images without a
    grasp add nothing. Under the trainer's bfloat16 autocast (its default) the blur and the
    softmax run in bfloat16, as round 12 of docs/studies/grconvnet_training.md trained (its
    weights depend on it); --fp32 runs them in float32."""
    qb = _gaussian_blur(q.float(), sigma).flatten(1) / temperature
    grasp = tq.flatten(1) > 0
    right = angle_correct_quality(tq, tc, ts, c, s).flatten(1) > 0
    right = torch.where(right.any(1, keepdim=True), right, grasp)
    has = grasp.any(1)
    if not bool(has.any()):
        return qb.sum() * 0.0
    gap = torch.logsumexp(qb, 1) - torch.logsumexp(qb.masked_fill(~right, float("-inf")), 1)
    return gap[has].mean()


class ResidualBlock(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c, c, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, c, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(c)

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        return self.bn2(self.conv2(y)) + x


class GRConvNet(nn.Module):
    def __init__(self, config: GRConvNetConfig | None = None):
        super().__init__()
        self.config = config or GRConvNetConfig()
        c, n = self.config.channels, self.config.in_channels
        self.conv1 = nn.Conv2d(n, c, 9, stride=1, padding=4)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, 2 * c, 4, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(2 * c)
        self.conv3 = nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1)
        self.bn3 = nn.BatchNorm2d(4 * c)
        self.res = nn.Sequential(*[ResidualBlock(4 * c) for _ in range(5)])
        self.conv4 = nn.ConvTranspose2d(4 * c, 2 * c, 4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(2 * c)
        self.conv5 = nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, 9, stride=1, padding=4)
        self.q = nn.Conv2d(c, 1, 2)
        self.cos = nn.Conv2d(c, 1, 2)
        self.sin = nn.Conv2d(c, 1, 2)
        self.width = nn.Conv2d(c, 1, 2)
        self.dropout = nn.Dropout(self.config.dropout)

    def forward(self, x):
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = F.relu(self.bn3(self.conv3(x)))
        x = self.res(x)
        x = F.relu(self.bn4(self.conv4(x)))
        x = F.relu(self.bn5(self.conv5(x)))
        x = self.dropout(self.conv6(x))
        return self.q(x), self.cos(x), self.sin(x), self.width(x)

    def loss(self, x, targets, masked: bool = True, quality_target: str = "grasp"):
        """Sum of the four smooth-L1 terms; targets = (q, cos, sin, width) tensors like the outputs.

        masked: the angle and width terms count only where a grasp is (q target > 0), averaged
        over those pixels. Unmasked (the published loss), the zero background of those maps
        dominates and on this data the angle heads stayed at zero after three epochs (every
        prediction near 0 degrees); the decoder reads angle and width only at q peaks anyway.
        quality_target: QUALITY_TARGETS: "angle_correct" regresses quality on angle_correct_quality
        (and then, as rounds 10 and 11 trained, masks the angle and width terms with that target
        too, so a pixel whose angle is wrong no longer teaches the angle); "ranked" regresses the
        grasp target, masks with it, and adds RANK_WEIGHT x peak_ranking_loss."""
        q, c, s, w = self(x)
        tq, tc, ts, tw = targets
        target = check_quality_target(quality_target)
        if target == "angle_correct":
            tq = angle_correct_quality(tq, tc, ts, c.detach().float(), s.detach().float())
        loss = F.smooth_l1_loss(q, tq)
        if target == "ranked":
            loss = loss + RANK_WEIGHT * peak_ranking_loss(q, tq, tc, ts, c.detach().float(), s.detach().float())
        if not masked:
            return loss + F.smooth_l1_loss(c, tc) + F.smooth_l1_loss(s, ts) + F.smooth_l1_loss(w, tw)
        m = (tq > 0).to(q.dtype)
        n = m.sum().clamp(min=1.0)
        for p, t in ((c, tc), (s, ts), (w, tw)):
            loss = loss + (F.smooth_l1_loss(p, t, reduction="none") * m).sum() / n
        return loss


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def save_model(model: GRConvNet, path, extra: dict | None = None) -> Path:
    """Writes PATH (state_dict) and PATH with .json (config + extra)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), path)
    meta = {"architecture": "GRConvNet", "config": asdict(model.config), **(extra or {}),
            **pairing(path, asdict(model.config))}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2))
    return path


def load_model(path) -> GRConvNet:
    """Loads weights saved by save_model; a missing, corrupt or mismatched file is a WeightsError."""
    path = Path(path)
    cfg_path = path.with_suffix(".json")
    if not path.is_file():
        raise WeightsError(f"{path}: no such weights file (train one with `drake-grasp train grconvnet`)")
    if not cfg_path.is_file():
        raise WeightsError(f"{cfg_path}: missing config next to the weights")
    try:
        meta = json.loads(cfg_path.read_text())
        config = GRConvNetConfig(**meta["config"])
    except (ValueError, KeyError, TypeError) as e:
        raise WeightsError(f"{cfg_path}: bad config ({e})") from None
    check_pairing(path, meta)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise WeightsError(f"{path}: not a readable state_dict ({type(e).__name__}: {e})") from None
    model = GRConvNet(config)
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError) as e:
        raise WeightsError(f"{path}: weights do not fit a GR-ConvNet with {config} ({e})") from None
    model.eval()
    return model
