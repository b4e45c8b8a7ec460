"""Grasp rectangles: geometry, IoU against hand-computed cases, angle wrap, the Cornell metric and files."""

import math

import numpy as np
import pytest

from drake_grasp.niryo.rectangles import (
    GraspRectangle,
    angle_difference,
    cornell_correct,
    polygon_iou,
    read_cornell,
    wrap_angle,
    write_cornell,
)


def test_axis_aligned_corners_and_round_trip():
    r = GraspRectangle(100, 50, 0.0, 40, 20)
    np.testing.assert_allclose(r.corners(), [[80, 40], [120, 40], [120, 60], [80, 60]])
    back = GraspRectangle.from_corners(r.corners())
    assert (back.x, back.y, back.width, back.jaw) == pytest.approx((100, 50, 40, 20))
    assert back.angle == pytest.approx(0.0)


def test_angle_is_counter_clockwise_on_screen():
    r = GraspRectangle(0, 0, math.pi / 4, 2 * math.sqrt(2), 1)
    # closing axis points right and up on screen (image y decreases)
    np.testing.assert_allclose(r.corners()[1] - r.corners()[0], [2, -2], atol=1e-12)


def test_iou_hand_computed():
    a = GraspRectangle(0, 0, 0, 2, 2)
    assert a.iou(a) == pytest.approx(1.0)
    b = GraspRectangle(1, 0, 0, 2, 2)  # overlap 1x2 = 2, union 6
    assert a.iou(b) == pytest.approx(2 / 6)
    c = GraspRectangle(10, 0, 0, 2, 2)
    assert a.iou(c) == 0.0
    # a square and the same square turned 45 deg: intersection is the regular octagon
    d = GraspRectangle(0, 0, math.pi / 4, 2, 2)
    octagon = 8 * (math.sqrt(2) - 1)  # area of the octagon in a 2x2 square
    assert a.iou(d) == pytest.approx(octagon / (8 - octagon))
    # containment: small inside big
    small = GraspRectangle(0, 0, 0.3, 1, 1)
    big = GraspRectangle(0, 0, 0.0, 4, 4)
    assert small.iou(big) == pytest.approx(1 / 16)


def test_polygon_iou_ignores_winding():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert polygon_iou(sq, sq[::-1]) == pytest.approx(1.0)


@pytest.mark.parametrize("a, b, diff", [(math.radians(89), math.radians(-89), math.radians(2)),
                                        (math.pi / 2, -math.pi / 2, 0.0), (0.1, 0.1 + math.pi, 0.0),
                                        (math.radians(80), math.radians(-20), math.radians(80))])
def test_angle_wraps_at_plus_minus_90(a, b, diff):
    assert angle_difference(a, b) == pytest.approx(diff, abs=1e-9)
    assert -math.pi / 2 <= wrap_angle(a + 7 * math.pi) < math.pi / 2


def test_cornell_metric_needs_iou_and_angle():
    gt = [GraspRectangle(100, 100, math.radians(89), 60, 20)]
    # same place, angle -89 deg: 2 deg away after wrap-around -> correct
    assert cornell_correct(GraspRectangle(100, 100, math.radians(-89), 60, 20), gt)
    # 40 deg away -> wrong even with a big overlap
    assert not cornell_correct(GraspRectangle(100, 100, math.radians(49), 60, 20), gt)
    # right angle, too far away -> IoU 0
    assert not cornell_correct(GraspRectangle(200, 100, math.radians(89), 60, 20), gt)


def test_cornell_file_round_trip_and_errors(tmp_path):
    rects = [GraspRectangle(10, 20, 0.3, 30, 12), GraspRectangle(50, 60, -1.2, 18, 9)]
    p = tmp_path / "pcd0100cpos.txt"
    write_cornell(p, rects)
    back = read_cornell(p)
    for a, b in zip(rects, back):
        assert (a.x, a.y, a.angle, a.width, a.jaw) == pytest.approx((b.x, b.y, b.angle, b.width, b.jaw), abs=0.02)
    p.write_text("1 2\n3 4\n5 6\n")
    with pytest.raises(ValueError, match="trailing"):
        read_cornell(p)
    p.write_text("1 2\nthree 4\n")
    with pytest.raises(ValueError, match=":2:"):
        read_cornell(p)
    # the real Cornell set has rectangles with NaN corners: skipped
    p.write_text("NaN NaN\n1 1\n2 2\n3 3\n0 0\n4 0\n4 2\n0 2\n")
    assert len(read_cornell(p)) == 1


def test_a_file_read_at_once_gives_the_rectangles_of_the_line_by_line_reader(tmp_path):
    """The fast path of read_cornell (a thousand-rectangle file at once) returns what the reader
    that names bad lines returns, float for float; a file it cannot take goes to that reader."""
    from drake_grasp.niryo.rectangles import _read_cornell_lines

    rng = np.random.default_rng(5)
    rects = [GraspRectangle(*rng.uniform([0, 0, -1.5, 5, 3], [640, 480, 1.5, 90, 30])) for _ in range(500)]
    p = tmp_path / "pcd0100cpos.txt"
    write_cornell(p, rects)
    with open(p, "a") as f:
        f.write("\nNaN NaN\n1 1\n2 2\n3 3\n\n")
    assert read_cornell(p) == _read_cornell_lines(p) and len(read_cornell(p)) == 500
    p.write_text("1 2\n3 4\n5 6\n7 8 9\n")  # 8 numbers on 4 lines: the line reader names line 4
    with pytest.raises(ValueError, match=r":4: expected 'x y', got '7 8 9'"):
        read_cornell(p)
    p.write_text("# a comment\n1 2\n3 4\n5 6\n")
    with pytest.raises(ValueError, match=r":1: expected 'x y'"):
        read_cornell(p)
    p.write_text("\n\n")
    assert read_cornell(p) == []
