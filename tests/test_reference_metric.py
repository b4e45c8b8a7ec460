"""The reference-compatible Cornell metric: its decoder and its IoU behave as the GR-ConvNet
reference code's do (border-excluded peaks, pixel-counted IoU dropping negative pixels, angle test)."""

import math

import numpy as np
import pytest

from drake_grasp.niryo import reference_metric as R
from drake_grasp.niryo.grconvnet import GRConvNetConfig
from drake_grasp.niryo.rectangles import GraspRectangle


def maps(size=224, peak=(112, 100), angle=0.3, width_px=40.0, q_peak=0.9):
    q = np.zeros((size, size), np.float32)
    q[peak] = q_peak
    q = np.maximum(q, 0.0)
    import cv2

    q = cv2.GaussianBlur(q, (0, 0), 3.0)
    q *= q_peak / q.max()
    c = np.full_like(q, math.cos(2 * angle))
    s = np.full_like(q, math.sin(2 * angle))
    w = np.full_like(q, width_px / GRConvNetConfig().width_norm)
    return q, c, s, w


def test_the_top_peak_angle_and_width_are_decoded():
    (r, c), ang, length, jaw = R.decode_top(maps(), GRConvNetConfig())
    assert (r, c) == (112, 100) and ang == pytest.approx(0.3, abs=1e-5)
    assert length == pytest.approx(40.0, rel=1e-4) and jaw == pytest.approx(20.0, rel=1e-4)


def test_a_peak_within_20_px_of_the_edge_is_never_returned():
    assert R.decode_top(maps(peak=(10, 112)), GRConvNetConfig()) is None
    assert R.decode_top(maps(peak=(112, 215)), GRConvNetConfig()) is None
    assert R.decode_top(maps(peak=(21, 112)), GRConvNetConfig()) is not None
    assert R.decode_top(maps(q_peak=0.15), GRConvNetConfig()) is None  # below threshold_abs


def test_pixel_counted_iou_and_its_clipping():
    sq = lambda r0, c0, n: np.array([[r0, c0], [r0, c0 + n], [r0 + n, c0 + n], [r0 + n, c0]], float)
    assert R.iou(sq(10, 10, 20), sq(10, 10, 20)) == 1.0
    assert R.iou(sq(10, 10, 20), sq(100, 100, 20)) == 0.0
    half = R.iou(sq(10, 10, 20), sq(10, 20, 20))
    assert 0.3 < half < 0.36  # ~ 1/3 of the union, counted in pixels
    # a rectangle half above row 0: its pixels at negative rows are dropped, so it matches more
    assert R.iou(sq(-10, 10, 20), sq(0, 10, 10)) > R.iou(sq(-10, 10, 20) + [50, 0], sq(50, 10, 10))


def test_matching_needs_the_angle_and_the_overlap():
    g = GraspRectangle(100.0, 90.0, 0.2, 40.0, 20.0)
    truth = np.stack([np.rint(g.corners())[:, 1], np.rint(g.corners())[:, 0]], axis=1)  # (row, col)
    assert R.points_angle(truth) == pytest.approx(0.2, abs=0.05)
    pred = R.grasp_points((90.0, 100.0), 0.2, 40.0, 20.0)
    assert R.matches(pred, 0.2, [truth])
    assert not R.matches(R.grasp_points((90.0, 100.0), 0.2 + math.radians(35), 40.0, 20.0), 0.2 + math.radians(35), [truth])
    assert not R.matches(R.grasp_points((90.0, 160.0), 0.2, 40.0, 20.0), 0.2, [truth])
    assert not R.matches(pred, 0.2, [])  # no ground truth: a miss, as the reference counts it
