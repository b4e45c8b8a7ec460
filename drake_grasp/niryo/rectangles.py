"""Grasp rectangles in an image, their IoU, and the Cornell metric.

A GraspRectangle is a parallel-jaw grasp seen in an image: centre (x = column, y = row, pixels),
angle of the closing axis (radians, counter-clockwise as seen on screen, i.e. measured with the
image y axis pointing up, wrapped to [-pi/2, pi/2)), width (the jaw opening along that axis, px)
and jaw length (across it, px).

Cornell files list a rectangle as four corners "x y", the first edge (p0 -> p1) along the closing
axis and the second (p1 -> p2) along the jaw, which is the order `corners()` returns.
The Cornell metric: a prediction is correct when IoU > 0.25 with some ground-truth rectangle whose
angle is within 30 degrees of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# How the decoder ranks (and thresholds) its peaks. "quality": the quality map, as the GR-ConvNet
# reference does. "quality_x_angle_certainty" (the default since 2026-12-25): quality times the
# length of the angle vector sqrt(cos^2 2θ + sin^2 2θ), which shrinks where the network's angle is
# torn between two; it passed a test declared before its data existed
# (docs/studies/grconvnet_training.md, "Peaks ranked by angle certainty").
RANKINGS = ("quality", "quality_x_angle_certainty")
DEFAULT_RANKING = "quality_x_angle_certainty"


def check_ranking(ranking: str) -> str:
    if ranking not in RANKINGS:
        raise ValueError(f"ranking must be one of {RANKINGS}, not {ranking!r}")
    return ranking


IOU_THRESHOLD = 0.25
ANGLE_THRESHOLD = math.radians(30.0)


def wrap_angle(theta):
    """Grasp angles are symmetric under a half turn: wrap to [-pi/2, pi/2)."""
    return (np.asarray(theta) + math.pi / 2) % math.pi - math.pi / 2


def angle_difference(a, b):
    """Smallest absolute difference between two grasp angles (in [0, pi/2])."""
    return np.abs(wrap_angle(np.asarray(a) - np.asarray(b)))


@dataclass(frozen=True)
class GraspRectangle:
    x: float
    y: float
    angle: float
    width: float
    jaw: float
    quality: float = 1.0

    @property
    def center(self) -> np.ndarray:
        return np.array([self.x, self.y])

    def axis(self) -> np.ndarray:
        """Unit closing axis in pixel coordinates (x right, y down)."""
        return np.array([math.cos(self.angle), -math.sin(self.angle)])

    def corners(self) -> np.ndarray:
        a = self.axis()
        b = np.array([-a[1], a[0]])
        c = self.center
        hw, hj = self.width / 2, self.jaw / 2
        return np.array([c - hw * a - hj * b, c + hw * a - hj * b, c + hw * a + hj * b, c - hw * a + hj * b])

    @classmethod
    def from_corners(cls, pts, quality: float = 1.0) -> "GraspRectangle":
        """The rectangle of four corners in the Cornell order (one arithmetic with a file's many:
        rectangles_from_corners)."""
        r = rectangles_from_corners(np.asarray(pts, dtype=float).reshape(1, 4, 2))[0]
        return r if quality == 1.0 else cls(r.x, r.y, r.angle, r.width, r.jaw, quality)

    def scaled(self, k: float) -> "GraspRectangle":
        return GraspRectangle(self.x, self.y, self.angle, self.width * k, self.jaw * k, self.quality)

    def iou(self, other: "GraspRectangle") -> float:
        return polygon_iou(self.corners(), other.corners())

    def as_dict(self) -> dict:
        return {"center_px": [self.x, self.y], "angle_deg": math.degrees(self.angle), "width_px": self.width,
                "jaw_px": self.jaw, "quality": self.quality}


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _clip(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: subject polygon clipped by a convex clip polygon (either winding)."""
    sign = 1.0 if _signed_area(clip) > 0 else -1.0
    out = list(subject)
    for i in range(len(clip)):
        a, b = clip[i], clip[(i + 1) % len(clip)]
        inp, out = out, []
        if not inp:
            break

        def inside(p):
            return sign * ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])) >= 0

        for j in range(len(inp)):
            p, q = inp[j], inp[(j + 1) % len(inp)]
            if inside(q):
                if not inside(p):
                    out.append(_intersect(p, q, a, b))
                out.append(q)
            elif inside(p):
                out.append(_intersect(p, q, a, b))
    return np.array(out) if out else np.zeros((0, 2))


def _signed_area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * (float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _intersect(p, q, a, b):
    d1, d2 = q - p, b - a
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-15:
        return q
    t = ((a[0] - p[0]) * d2[1] - (a[1] - p[1]) * d2[0]) / den
    return p + t * d1


def polygon_iou(p: np.ndarray, q: np.ndarray) -> float:
    """Intersection over union of two convex polygons (exact)."""
    inter = _clip(np.asarray(p, float), np.asarray(q, float))
    ia = _area(inter) if len(inter) >= 3 else 0.0
    union = _area(np.asarray(p, float)) + _area(np.asarray(q, float)) - ia
    return ia / union if union > 0 else 0.0


def cornell_correct(pred: GraspRectangle, truths: list[GraspRectangle], iou_threshold: float = IOU_THRESHOLD,
                    angle_threshold: float = ANGLE_THRESHOLD) -> bool:
    for g in truths:
        if angle_difference(pred.angle, g.angle) <= angle_threshold and pred.iou(g) > iou_threshold:
            return True
    return False


def cornell_text(rects: list[GraspRectangle]) -> str:
    """A cpos/cneg file's text: four corner lines "x y" per rectangle."""
    lines = []
    for r in rects:
        for x, y in r.corners():
            lines.append(f"{x:.2f} {y:.2f}")
    return "\n".join(lines) + ("\n" if lines else "")


def write_cornell(path, rects: list[GraspRectangle]) -> None:
    with open(path, "w") as f:
        f.write(cornell_text(rects))


def rectangles_from_corners(corners) -> list[GraspRectangle]:
    """The rectangles of an (N, 4, 2) array of corners (Cornell order) at once; the angle is
    math.atan2's, as it was when each rectangle was read alone."""
    a = np.asarray(corners, dtype=float).reshape(-1, 4, 2)
    c = a.mean(axis=1)
    d = a[:, 1] - a[:, 0]
    e = a[:, 2] - a[:, 1]
    width = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    jaw = np.sqrt(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1])
    angle = wrap_angle(np.array([math.atan2(-v, u) for u, v in d.tolist()]))
    return [GraspRectangle(x, y, t, w, j) for x, y, t, w, j in
            zip(c[:, 0].tolist(), c[:, 1].tolist(), angle.tolist(), width.tolist(), jaw.tolist())]


def read_cornell(path) -> list[GraspRectangle]:
    """Rectangles of a cpos/cneg file; rectangles with NaN corners (as in the real Cornell set) are
    skipped. A malformed line raises ValueError naming the file and line.

    A well-formed file is parsed at once (about 8x faster than line by line, for files of a
    thousand rectangles); any other goes line by line, which names the first bad line."""
    import io

    with open(path) as f:
        text = f.read()
    if not text.strip():
        return []
    try:
        a = np.loadtxt(io.StringIO(text), ndmin=2, comments=None)
    except ValueError:
        a = None
    if a is not None and a.shape[1] == 2 and len(a) % 4 == 0:
        a = a.reshape(-1, 4, 2)
        return rectangles_from_corners(a[np.all(np.isfinite(a), axis=(1, 2))])
    return _read_cornell_lines(path)


def _read_cornell_lines(path) -> list[GraspRectangle]:
    rects, pts = [], []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            parts = line.split()
            if len(parts) != 2:
                raise ValueError(f"{path}:{n}: expected 'x y', got {line.strip()!r}")
            try:
                pts.append((float(parts[0]), float(parts[1])))
            except ValueError:
                raise ValueError(f"{path}:{n}: not numbers: {line.strip()!r}") from None
            if len(pts) == 4:
                a = np.array(pts)
                if np.all(np.isfinite(a)):
                    rects.append(GraspRectangle.from_corners(a))
                pts = []
    if pts:
        raise ValueError(f"{path}: {len(pts)} trailing corner line(s); rectangles need 4")
    return rects
