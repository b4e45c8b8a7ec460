"""The Cornell metric as the GR-ConvNet reference code scores it (`eval grconvnet --metric reference`),
beside the project's exact metric (niryo/train.py evaluate), so that a comparison with published
Cornell figures is like for like.

What differs from the exact metric (facts of the reference code, shared/docs/STACK_FACTS.md):
- decoding: q, angle and width maps blurred (sigma 2, 2, 1) with the angle taken from atan2 before
  the blur; the top peak found by scikit-image's peak_local_max(min_distance=20, threshold_abs=0.2),
  which never returns a peak within 20 px of the crop's edge;
- the predicted rectangle is the reference's: its length the width map's value, its jaw half of it;
- ground truth: every rectangle of the image (not only those whose centre falls in the crop), its
  corners rounded to whole pixels in the image, the crop at a whole-pixel offset (its centre
  rounded);
- IoU counted in pixels (scikit-image's polygon rasterisation), which drops pixels at a row or
  column < 0; the angle test is |Δθ| mod π < 30°, then IoU > 0.25;
- every image counts, also one whose crop holds no ground-truth rectangle (a miss).
The width scale is this network's own (its config's width_norm): the reference's training/inference
width mismatch (/112 vs x150) is a bug of that code, not part of its metric.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from skimage.draw import polygon
from skimage.feature import peak_local_max
from skimage.filters import gaussian

from drake_grasp.core.training import progress_line
from drake_grasp.niryo.grconvnet import GRConvNet, GRConvNetConfig
from drake_grasp.niryo.preprocess import crop_transform, network_input

MIN_DISTANCE = 20
THRESHOLD_ABS = 0.2
ANGLE_THRESHOLD = math.pi / 6
IOU_THRESHOLD = 0.25


def decode_top(outputs, config: GRConvNetConfig):
    """The reference decoder's top grasp: ((row, col), angle, length, jaw), or None without a peak."""
    q, c, s, w = [o.detach().cpu().numpy().squeeze() if torch.is_tensor(o) else np.asarray(o).squeeze() for o in outputs]
    ang = np.arctan2(s, c) / 2.0
    q = gaussian(q, 2.0, preserve_range=True)
    ang = gaussian(ang, 2.0, preserve_range=True)
    w = gaussian(w * config.width_norm, 1.0, preserve_range=True)
    peaks = peak_local_max(q, min_distance=MIN_DISTANCE, threshold_abs=THRESHOLD_ABS, num_peaks=1)
    if len(peaks) == 0:
        return None
    r, col = (int(v) for v in peaks[0])
    length = float(w[r, col])
    return (r, col), float(ang[r, col]), length, length / 2.0


def grasp_points(center, angle: float, length: float, jaw: float) -> np.ndarray:
    """The reference's rectangle of a grasp: 4 (row, col) corners."""
    xo, yo = math.cos(angle), math.sin(angle)
    y1, x1 = center[0] + length / 2 * yo, center[1] - length / 2 * xo
    y2, x2 = center[0] - length / 2 * yo, center[1] + length / 2 * xo
    return np.array([[y1 - jaw / 2 * xo, x1 - jaw / 2 * yo], [y2 - jaw / 2 * xo, x2 - jaw / 2 * yo],
                     [y2 + jaw / 2 * xo, x2 + jaw / 2 * yo], [y1 + jaw / 2 * xo, x1 + jaw / 2 * yo]], dtype=float)


def points_angle(points: np.ndarray) -> float:
    """A ground-truth rectangle's angle as the reference computes it from its first edge."""
    dx = points[1, 1] - points[0, 1]
    dy = points[1, 0] - points[0, 0]
    return (math.atan2(-dy, dx) + math.pi / 2) % math.pi - math.pi / 2


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Pixel-counted IoU of two (row, col) polygons (pixels at negative rows or columns dropped)."""
    rr1, cc1 = polygon(a[:, 0], a[:, 1])
    rr2, cc2 = polygon(b[:, 0], b[:, 1])
    if not len(rr1) or not len(rr2):
        return 0.0
    canvas = np.zeros((max(rr1.max(), rr2.max()) + 1, max(cc1.max(), cc2.max()) + 1))
    canvas[rr1, cc1] += 1
    canvas[rr2, cc2] += 1
    union = np.sum(canvas > 0)
    return float(np.sum(canvas == 2) / union) if union else 0.0


def matches(pred: np.ndarray, pred_angle: float, truths: list[np.ndarray]) -> bool:
    for g in truths:
        if abs((pred_angle - points_angle(g) + math.pi / 2) % math.pi - math.pi / 2) > ANGLE_THRESHOLD:
            continue
        if iou(pred, g) > IOU_THRESHOLD:
            return True
    return False


def sample_case(sample, config: GRConvNetConfig):
    """(network input, ground truth (row, col) corner arrays in crop pixels) of a Cornell sample: the
    crop about its centre rounded to a whole pixel, every rectangle's corners rounded in the image."""
    rgb, depth, rects = sample.load()
    cx, cy = (int(round(v)) for v in sample.center_px(rgb.shape))
    M = crop_transform((cx, cy), config.size)
    x = network_input(rgb, depth, M, config)
    top, left = cy - config.size // 2, cx - config.size // 2
    truths = []
    for r in rects:
        xy = np.rint(r.corners())  # (x, y) image pixels, rounded
        truths.append(np.stack([xy[:, 1] - top, xy[:, 0] - left], axis=1))
    return x, truths


def evaluate_reference(model: GRConvNet, samples, config: GRConvNetConfig | None = None,
                       progress: str | None = None) -> dict:
    """Accuracy of the reference metric over every sample (a crop without ground truth is a miss).
    progress: a label for a progress line on stderr."""
    config = config or model.config
    model.eval()
    correct = no_truth = no_peak = 0
    with torch.no_grad():
        for k, s in enumerate(samples):
            progress_line(progress, k, len(samples))
            x, truths = sample_case(s, config)
            top = decode_top(model(torch.from_numpy(x)[None]), config)
            if not truths:
                no_truth += 1
            if top is None:
                no_peak += 1
                continue
            (r, c), ang, length, jaw = top
            correct += matches(grasp_points((r, c), ang, length, jaw), ang, truths)
    n = len(samples)
    progress_line(progress, n, n)
    return {"metric": "reference", "accuracy": correct / n if n else None, "images": n, "correct": correct,
            "images_without_ground_truth": no_truth, "images_without_peak": no_peak}
