"""The one preprocessing path of GR-ConvNet, shared by training, evaluation and the live detector,
plus its training targets and post-processing.

`crop_transform` maps image pixels to the 224x224 network input: a crop centred on the
workspace-centre pixel, optionally rotated and zoomed (the training augmentation). `network_input`
applies it to RGB and depth: depth invalid pixels (0, NaN, inf) are inpainted, then
clip((d - median) / depth_scale, -1, 1); RGB is scaled to [0, 1] minus its mean. The width map is
width_px / width_norm both in the targets and when decoding predictions (the public
implementation's traps: different normalisations in training and at inference).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from drake_grasp.niryo.rectangles import DEFAULT_RANKING, GraspRectangle, check_ranking, wrap_angle
from drake_grasp.niryo.grconvnet import MAP_BLUR_SIGMA, GRConvNetConfig
from drake_grasp.core.camera import valid_depth

Q_THRESHOLD = 0.2
PEAK_MIN_DISTANCE = 20


def crop_transform(center_px, size: int = 224, rotation: float = 0.0, zoom: float = 1.0) -> np.ndarray:
    """2x3 affine: image pixel -> network-input pixel. rotation (rad, counter-clockwise on screen)
    turns the content; zoom < 1 crops a smaller region (magnifies)."""
    M = cv2.getRotationMatrix2D((float(center_px[0]), float(center_px[1])), math.degrees(rotation), 1.0 / zoom)
    M[:, 2] += np.array([size / 2.0, size / 2.0]) - np.asarray(center_px, dtype=float)
    return M


def invert_affine(M: np.ndarray) -> np.ndarray:
    return cv2.invertAffineTransform(M)


def transform_rect(r: GraspRectangle, M: np.ndarray) -> GraspRectangle:
    c = M @ np.array([r.x, r.y, 1.0])
    scale = math.sqrt(abs(np.linalg.det(M[:, :2])))
    rot = math.atan2(-M[1, 0], M[0, 0])  # counter-clockwise on screen
    return GraspRectangle(float(c[0]), float(c[1]), float(wrap_angle(r.angle + rot)), r.width * scale,
                          r.jaw * scale, r.quality)


def transform_rects(rects: list[GraspRectangle], M: np.ndarray) -> list[GraspRectangle]:
    """[transform_rect(r, M) for r in rects] at once, to the bit: each centre goes through the same
    2x3-by-3 product (a stacked matmul), the rest is the same arithmetic element by element."""
    if not rects:
        return []
    xy1 = np.array([(r.x, r.y, 1.0) for r in rects])
    c = np.matmul(M[None], xy1[:, :, None])[:, :, 0]
    scale = math.sqrt(abs(np.linalg.det(M[:, :2])))
    rot = math.atan2(-M[1, 0], M[0, 0])
    angle = wrap_angle(np.array([r.angle for r in rects]) + rot)
    return [GraspRectangle(x, y, t, r.width * scale, r.jaw * scale, r.quality)
            for x, y, t, r in zip(c[:, 0].tolist(), c[:, 1].tolist(), angle.tolist(), rects)]


def normalise_depth(depth: np.ndarray, depth_scale: float) -> np.ndarray:
    d = np.asarray(depth, dtype=np.float32)
    ok = valid_depth(d)
    if not ok.any():
        return np.zeros_like(d)
    med = float(np.median(d[ok]))
    if not ok.all():
        d = np.where(ok, d, med).astype(np.float32)
        d = cv2.inpaint(d, (~ok).astype(np.uint8), 3, cv2.INPAINT_NS)
    return np.clip((d - med) / depth_scale, -1.0, 1.0).astype(np.float32)


def network_input(rgb, depth, M: np.ndarray, config: GRConvNetConfig) -> np.ndarray:
    """(C, size, size) float32 input from full-size RGB (H, W, 3 uint8) and depth (H, W, metres)."""
    s = config.size
    d = cv2.warpAffine(np.asarray(depth, dtype=np.float32), M, (s, s), flags=cv2.INTER_NEAREST,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    chans = [normalise_depth(d, config.depth_scale)]
    if config.modality == "rgbd":
        c = cv2.warpAffine(np.asarray(rgb)[:, :, :3], M, (s, s), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        c = c.astype(np.float32) / 255.0
        c -= c.mean()
        chans += [c[:, :, 0], c[:, :, 1], c[:, :, 2]]
    return np.stack(chans, axis=0)


def grasp_targets(rects: list[GraspRectangle], config: GRConvNetConfig) -> np.ndarray:
    """(4, size, size) targets: q = 1 on the central third (along the opening) of each rectangle,
    cos 2θ, sin 2θ on the same pixels, width / width_norm.

    Where rectangles overlap, the one whose angle is nearest 0 (image horizontal) is drawn last and
    wins. Symmetric objects have several valid angles at the same pixels (a cube: two, a sphere:
    all); with them written in random order the angle target is a coin flip, its (smooth-)L1
    optimum is 0 and the angle heads learned nothing in three epochs. With the rule, the target
    is a function of the image: one valid mode, picked the same way everywhere."""
    s = config.size
    rects = sorted(rects, key=lambda r: -abs(r.angle))
    if not rects:
        return np.zeros((4, s, s), np.float32)
    # each rectangle's central third, corner by corner as GraspRectangle.corners() computes them
    # (the same arithmetic on arrays: the same pixels), drawn as its index + 1 into one label map
    # (hundreds of rectangles per image with the complete ground truth); the last drawn wins
    ang = [r.angle for r in rects]
    a = np.array([(math.cos(t), -math.sin(t)) for t in ang])
    b = np.stack([-a[:, 1], a[:, 0]], axis=1)
    c = np.array([(r.x, r.y) for r in rects])
    hw = np.array([r.width / 3.0 / 2 for r in rects])[:, None]
    hj = np.array([r.jaw / 2 for r in rects])[:, None]
    cores = np.round(np.stack([c - hw * a - hj * b, c + hw * a - hj * b, c + hw * a + hj * b, c - hw * a + hj * b],
                              axis=1)).astype(np.int32)
    label = np.zeros((s, s), np.int32)
    for i, core in enumerate(cores, 1):
        cv2.fillConvexPoly(label, core, i)
    values = np.zeros((4, len(rects) + 1), np.float32)  # column 0: no rectangle
    values[0, 1:] = 1.0
    values[1, 1:] = [math.cos(2 * t) for t in ang]
    values[2, 1:] = [math.sin(2 * t) for t in ang]
    values[3, 1:] = [min(r.width / config.width_norm, 1.0) for r in rects]
    return values[:, label]


def decode(outputs, config: GRConvNetConfig, n: int = 5, threshold: float = Q_THRESHOLD,
           ranking: str = DEFAULT_RANKING):
    """Network outputs (tensors (1, 1, s, s) or arrays) -> ranked GraspRectangles in input pixels,
    and the filtered maps. The ranking score (RANKINGS: the quality map, or quality x the angle
    vector's length, taken per pixel before filtering) and the angle maps are Gaussian-blurred with
    sigma 2, width with sigma 1; peaks are local maxima of the score at least 20 px apart above the
    threshold, ranked by it; a rectangle's quality is its score."""
    check_ranking(ranking)
    q, c, s_, w = [o.detach().cpu().numpy().squeeze() if torch.is_tensor(o) else np.asarray(o).squeeze() for o in outputs]
    if ranking == "quality_x_angle_certainty":
        q = q * np.sqrt(c * c + s_ * s_)
    q = cv2.GaussianBlur(q.astype(np.float32), (0, 0), MAP_BLUR_SIGMA)
    c = cv2.GaussianBlur(c.astype(np.float32), (0, 0), MAP_BLUR_SIGMA)
    s_ = cv2.GaussianBlur(s_.astype(np.float32), (0, 0), MAP_BLUR_SIGMA)
    w = cv2.GaussianBlur(w.astype(np.float32), (0, 0), 1.0) * config.width_norm
    ang = 0.5 * np.arctan2(s_, c)
    k = 2 * PEAK_MIN_DISTANCE + 1
    peaks = (q >= cv2.dilate(q, np.ones((k, k), np.uint8))) & (q > threshold)
    ys, xs = np.nonzero(peaks)
    order = np.argsort(-q[ys, xs])[:n]
    rects = []
    for i in order:
        y, x = int(ys[i]), int(xs[i])
        width = max(float(w[y, x]), 1.0)
        rects.append(GraspRectangle(float(x), float(y), float(wrap_angle(ang[y, x])), width, width / 2.0, float(q[y, x])))
    return rects, {"q": q, "angle": ang, "width": w}
