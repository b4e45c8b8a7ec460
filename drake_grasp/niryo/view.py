"""Where GR-ConvNet looks: the crop's centre and zoom for one frame.

The source crops 224x224 pixels around the workspace-centre pixel, which at the GDPs' heights is
about 12 cm of table. A catalogue object fits in it; a user's 16 cm bottle lying down does not, and
a network that sees a body cut off by the crop's edge closes along it (docs/objects.md, "The
lying bottle"). With `ViewConfig(fit_object=True)` (`experiment niryo --view fit`), `fit_view`
finds the object in the depth image and, only when it cannot fit in the source's crop, centres the
crop on it and zooms out until it fits (at most `max_zoom`). An object that fits keeps the source's
crop exactly. The default is the source's crop always: measured on the full protocol, fitting
turns the lying bottle's rectangles across it but does not make them hold (docs/objects.md).

The object is what stands `min_height_m` above the table plane, and the plane is fitted in inverse
depth (for a plane seen by a pinhole camera, 1/depth is exactly linear in the pixel coordinates,
tilted views included), by least squares repeated on the pixels not above it; no randomness. Only
connected pieces with pixels inside the source's crop count, so the marker plates (3 mm) and what
lies outside the workspace do not.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from drake_grasp.core.camera import valid_depth


@dataclass(frozen=True)
class ViewConfig:
    """fit_object: zoom out onto an object that does not fit in the source's crop (False, the
    default: always the source's crop). margin_px: the free border the object must keep inside the
    crop (input pixels). min_height_m: what stands this far above the table is the object.
    max_zoom: the most the crop grows (1.5: 336 image pixels, objects at 0.67 of their trained size;
    training zooms between 0.7 and 1.0, so 1.43 mirrors it)."""

    fit_object: bool = False
    margin_px: int = 8
    min_height_m: float = 0.01
    max_zoom: float = 1.5

    def __post_init__(self):
        if self.margin_px < 0:
            raise ValueError(f"margin_px must be >= 0, not {self.margin_px}")
        if self.min_height_m <= 0:
            raise ValueError(f"min_height_m must be > 0, not {self.min_height_m}")
        if self.max_zoom < 1.0:
            raise ValueError(f"max_zoom must be >= 1, not {self.max_zoom}")

    def as_config(self) -> dict:
        return asdict(self)


DEFAULT_VIEW = SOURCE_VIEW = ViewConfig()
FIT_VIEW = ViewConfig(fit_object=True)
_PLANE_STRIDE = 4
_PLANE_ROUNDS = 5
_PLANE_ABOVE_M = 0.004  # a pixel this far above the current plane is left out of the next fit
_MIN_PIECE_PX = 30


def table_inverse_depth(depth: np.ndarray, center_px, half: int) -> np.ndarray | None:
    """(a, b, c) with 1/depth = a u + b v + c on the table, fitted in the window of half-size
    `half` around center_px; None without enough valid pixels."""
    h, w = depth.shape
    u0, v0 = int(round(center_px[0])), int(round(center_px[1]))
    vs, us = np.mgrid[max(v0 - half, 0):min(v0 + half, h):_PLANE_STRIDE,
                      max(u0 - half, 0):min(u0 + half, w):_PLANE_STRIDE]
    d = depth[vs, us]
    ok = valid_depth(d)
    if ok.sum() < 50:
        return None
    d = d[ok].astype(float)
    A = np.column_stack([us[ok], vs[ok], np.ones(d.size)]).astype(float)
    keep = np.ones(d.size, bool)
    coef = None
    for _ in range(_PLANE_ROUNDS):
        if keep.sum() < 3:
            break
        coef = np.linalg.lstsq(A[keep], 1.0 / d[keep], rcond=None)[0]
        keep = d - 1.0 / (A @ coef) > -_PLANE_ABOVE_M
    return coef


def object_box(depth: np.ndarray, center_px, size: int, view: ViewConfig = FIT_VIEW):
    """(u0, v0, u1, v1) image bounding box of what stands on the table and reaches into the
    size x size crop around center_px; None when nothing does."""
    depth = np.asarray(depth, dtype=np.float32)
    coef = table_inverse_depth(depth, center_px, size)
    if coef is None:
        return None
    h, w = depth.shape
    vv, uu = np.mgrid[0:h, 0:w]
    with np.errstate(divide="ignore", invalid="ignore"):
        table = 1.0 / (coef[0] * uu + coef[1] * vv + coef[2])
    above = valid_depth(depth) & (table > 0) & (depth < table - view.min_height_m)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(above.astype(np.uint8), connectivity=8)
    c = np.asarray(center_px, dtype=float)
    lo = np.maximum(np.floor(c - size / 2), 0).astype(int)
    hi = np.minimum(np.ceil(c + size / 2), [w, h]).astype(int)
    inside = np.unique(labels[lo[1]:hi[1], lo[0]:hi[0]])
    boxes = [stats[i] for i in inside if i != 0 and stats[i][4] >= _MIN_PIECE_PX]
    if not boxes:
        return None
    b = np.array(boxes)
    return (int(b[:, 0].min()), int(b[:, 1].min()), int((b[:, 0] + b[:, 2]).max()), int((b[:, 1] + b[:, 3]).max()))


def fit_view(depth: np.ndarray, center_px, size: int = 224, view: ViewConfig = DEFAULT_VIEW):
    """(crop centre, zoom) for this frame: the source's (center_px, 1.0) unless the object in the
    crop does not fit in it with view.margin_px to spare; then the object's box centre and the
    zoom that fits it, at most view.max_zoom."""
    c = np.asarray(center_px, dtype=float)
    if not view.fit_object:
        return c, 1.0
    box = object_box(depth, c, size, view)
    if box is None:
        return c, 1.0
    extent = max(box[2] - box[0], box[3] - box[1])
    if extent + 2 * view.margin_px <= size:
        return c, 1.0
    centre = np.array([(box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0])
    return centre, float(min((extent + 2 * view.margin_px) / size, view.max_zoom))
