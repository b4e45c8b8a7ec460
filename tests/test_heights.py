"""niryo.heights: how low a vertical grasp's TCP goes, on synthetic surface points."""

import numpy as np
import pytest

from drake_grasp.niryo.heights import GRASP_HEIGHTS, MAX_GRASP_DEPTH, check_grasp_height, tcp_height, widest_height

R = 0.032  # a lying cylinder's radius (the imported test bottle's body)
DEPTH = 0.015


def lying_cylinder(r=R, n=400):
    """Its upper half as seen from above: offsets across its axis and heights, the axis at z = r."""
    t = np.linspace(0.01, np.pi - 0.01, n)
    return r * np.cos(t), r + r * np.sin(t)


def box_top(half=0.025, z=0.06, n=200):
    s = np.linspace(-half, half, n)
    return s, np.full_like(s, z)


def test_a_lying_cylinder_is_grasped_near_its_equator_and_the_top_rule_is_unchanged():
    s, h = lying_cylinder()
    top = h.max()
    assert tcp_height(top, DEPTH, s, h, 0.045, "top") == pytest.approx(top - DEPTH)
    z = tcp_height(top, DEPTH, s, h, 0.045, "widest")
    # the pads' centre within a few mm above the axis, not 1.7 cm above it
    assert R <= z <= R + 0.006
    assert z < top - DEPTH - 0.01


def test_a_box_is_grasped_as_before_from_above_and_with_its_near_wall_seen():
    s, h = box_top()
    assert tcp_height(0.06, DEPTH, s, h, 0.045, "widest") == pytest.approx(0.06 - DEPTH)
    # a tilted view also sees the near wall, at the same outermost offset, down to 1 cm above the
    # table: the deeper side decides, so the pads go to the seen wall's middle (its faces are
    # vertical: as good a grasp as higher up)
    s2 = np.r_[s, np.full(100, 0.025)]
    h2 = np.r_[h, np.linspace(0.01, 0.06, 100)]
    assert tcp_height(0.06, DEPTH, s2, h2, 0.045, "widest") == pytest.approx(0.035, abs=0.002)


def test_the_deeper_side_decides_so_an_occluded_far_side_does_not_hold_the_grasp_up():
    s, h = lying_cylinder()
    # a tilted view sees the far side (s < 0) only down to 1.5 cm above the axis
    seen = (s > 0) | (h > R + 0.015)
    z = tcp_height(h.max(), DEPTH, s[seen], h[seen], 0.045, "widest")
    assert R <= z <= R + 0.006


def test_no_descent_where_the_widest_part_would_not_pass_the_opened_fingers_or_a_side_is_unseen():
    s, h = lying_cylinder()
    top = h.max()
    assert widest_height(s, h, reach=R + 0.002) == float("inf")  # within GAP_MARGIN of the reach
    assert tcp_height(top, DEPTH, s, h, R + 0.002, "widest") == pytest.approx(top - DEPTH)
    # one side seen, the other by 4 points (fewer than MIN_SIDE_POINTS): its widest height is unknown
    few = np.r_[s[s > 0], -0.01, -0.011, -0.012, -0.013]
    few_h = np.r_[h[s > 0], 0.06, 0.06, 0.06, 0.06]
    assert widest_height(few, few_h, 0.045) == float("inf")
    assert widest_height(np.r_[few, -0.014], np.r_[few_h, 0.06], 0.045) < float("inf")


def test_no_descent_onto_a_shoulder_that_goes_on_beyond_the_window():
    # a standing bottle seen from above, a rectangle across its 2.6 cm neck: within the window
    # (here 2.75 cm either side) the shoulder falls away from the lip and reaches the window's edge
    s = np.linspace(-0.0275, 0.0275, 551)
    h = np.where(np.abs(s) <= 0.013, 0.16, 0.14 - (np.abs(s) - 0.013) / 0.019 * 0.02)
    assert widest_height(s, h, reach=0.0275) == float("inf")
    assert tcp_height(0.16, DEPTH, s, h, 0.0275, "widest") == pytest.approx(0.16 - DEPTH)
    # the same points in a wider window end inside it, and are taken as the object's widest
    assert widest_height(s, h, reach=0.04) < 0.14


def test_never_deeper_than_max_grasp_depth_below_the_top():
    s, h = lying_cylinder(r=0.06)  # a 12 cm drum: its equator 6 cm below the top
    z = tcp_height(h.max(), DEPTH, s, h, 0.09, "widest")
    assert z == pytest.approx(h.max() - MAX_GRASP_DEPTH)


def test_an_unknown_rule_is_one_clear_error():
    assert check_grasp_height("widest") == "widest" and "top" in GRASP_HEIGHTS
    with pytest.raises(ValueError, match="grasp_height must be one of top, widest, not 'deep'"):
        tcp_height(0.06, DEPTH, [0.0], [0.06], 0.045, "deep")
