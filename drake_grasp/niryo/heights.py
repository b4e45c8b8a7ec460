"""How low the TCP goes on a vertical grasp (niryo.detector.vertical_grasp_point).

Two rules (TrialConfig.grasp_height, recorded in every campaign that runs GR-ConvNet):

- "top": the pads' centre (the TCP) GRASP_DEPTH below the highest object point between the jaws.
  The rule of every campaign stored before the field, and of the hold tables' labels
  (niryo.holds).
- "widest" (the default): no higher than "top", and no higher than the height where the object
  between the jaws is widest along the closing axis, as the surface points show it. Seen from
  above, a box's outermost points are its top edges, so the rule changes nothing there (from a
  lateral view, see below). On a round body lying on
  its side with a radius near 3 cm or more (the imported bottle's 3.2 cm), "top" puts the pads'
  lower edge at or above the equator, where the contact normal tilts toward the closing fingers'
  squeeze and the body is pressed out of the grasp; "widest" puts the pads across the equator.
  A thinner body's equator is already within the pads. In the gripper-only test
  (core.holds) the imported bottle lying down held 17 of 24 candidates near its centre of mass at
  "top" (1.5 cm below its top), 23 at 2.2 cm and 24 at 3.0 cm below (docs/studies/grasp_height.md).

Each side of the grasp centre along the closing axis gives its widest height: the median height
of the points within WIDEST_BAND of that side's outermost extent. The deeper side decides: a side
the view sees only down to its occlusion (the far side of a round body from a tilted view) shows
its lowest seen points as its widest, which is too high, while the near side shows its true
widest height. A box's near wall seen from a tilted view takes the grasp to the wall's middle,
which its vertical faces hold as well as the top. (The shallower side deciding was tried first:
on the lying bottle it went less deep from the lateral views, 9/21 against 12/21;
docs/studies/grasp_height.md.) No descent where a side has fewer than MIN_SIDE_POINTS points, or
where a side's outermost point comes within GAP_MARGIN of the reach: the edge of the window the
points were taken from (the object goes on beyond it, so its widest part is not seen: e.g. a
shoulder falling away beside a narrow rectangle across a neck) or the opened finger (the part below would
not pass between the fingers), whichever is nearer; and never more than MAX_GRASP_DEPTH below the
top.

numpy only (the CLI imports the names without torch).
"""

from __future__ import annotations

import numpy as np

GRASP_HEIGHTS = ("top", "widest")
DEFAULT_GRASP_HEIGHT = "widest"
WIDEST_BAND = 0.001  # m: points this close to a side's outermost extent mark its widest height
MIN_SIDE_POINTS = 5
GAP_MARGIN = 0.003  # m between a side's widest extent and the reach (window edge or opened finger)
MAX_GRASP_DEPTH = 0.04  # m: the TCP never goes further below the top than this


def check_grasp_height(rule: str) -> str:
    if rule not in GRASP_HEIGHTS:
        raise ValueError(f"grasp_height must be one of {', '.join(GRASP_HEIGHTS)}, not {rule!r}")
    return rule


def widest_height(s: np.ndarray, h: np.ndarray, reach: float) -> float:
    """The height (m, world z) at which the object between the jaws is widest, or inf where no
    descent is justified. s: the points' signed offsets along the closing axis from the grasp
    centre; h: their heights; reach: how far from the centre they can tell (the nearer of the
    points' window edge and the opened finger)."""
    s, h = np.asarray(s, float), np.asarray(h, float)
    heights = []
    for side in (s > 0, s < 0):
        a, z = np.abs(s[side]), h[side]
        if len(a) < MIN_SIDE_POINTS:
            return float("inf")
        m = float(a.max())
        if m > reach - GAP_MARGIN:
            return float("inf")
        heights.append(float(np.median(z[a >= m - WIDEST_BAND])))
    return min(heights)


def tcp_height(top: float, grasp_depth: float, s, h, reach: float, rule: str) -> float:
    """The TCP's height before the table's bound: `grasp_depth` below `top` ("top"), or lower, down
    to the widest height and at most MAX_GRASP_DEPTH below `top` ("widest")."""
    z = top - grasp_depth
    if check_grasp_height(rule) == "widest":
        z = min(z, max(widest_height(s, h, reach), top - MAX_GRASP_DEPTH))
    return z
