"""The camera model shared by every stage that reads images (section 1.1's RealSense handler).

`CameraModel` holds pinhole intrinsics (Drake's camera frame is OpenCV's: z forward, x right,
y down) and provides `project(p_C) -> pixel` and `deproject(pixel, depth) -> p_C` (the
compute_point2image and compute_image2point services). Depth images are metres; Drake writes
0 for "too close" and +inf for "too far", and the noise model writes 0 for a missing pixel.

Invalid depth (0, negative, NaN, +inf) in `deproject`: with invalid="raise" (the default) it raises
`InvalidDepthError` naming the pixel and the value; with invalid="nan" those points come back as
NaN so that array callers can mask them (`valid_depth(z)` gives the mask).

`DepthNoise` is the switchable RealSense-like noise model: Gaussian noise whose standard deviation
grows with the square of the distance (stereo depth), and missing pixels at depth edges and at
random. It is seeded, and the same (seed, time) always gives the same noisy image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F
from pydrake.common.value import AbstractValue


class InvalidDepthError(ValueError):
    pass


@dataclass(frozen=True)
class CameraModel:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_config(cls, cfg) -> "CameraModel":
        return cls(int(cfg.width), int(cfg.height), float(cfg.fx), float(cfg.fy), float(cfg.cx), float(cfg.cy))

    @classmethod
    def from_sensor(cls, sensor) -> "CameraModel":
        """From a Drake RgbdSensor's colour camera (depth is rendered aligned to it here)."""
        i = sensor.default_color_render_camera().core().intrinsics()
        return cls(i.width(), i.height(), i.focal_x(), i.focal_y(), i.center_x(), i.center_y())

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def as_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}

    def project(self, p_C) -> np.ndarray:
        """Pixel (u, v) of camera-frame point(s) p_C (shape (3,) or (N, 3)). Points at or behind
        the camera plane (z <= 0) raise ValueError: they have no pixel."""
        p = np.asarray(p_C, dtype=float)
        single = p.ndim == 1
        p = np.atleast_2d(p)
        if np.any(p[:, 2] <= 0) or not np.all(np.isfinite(p)):
            raise ValueError("project: points must be finite and in front of the camera (z > 0)")
        uv = np.stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1)
        return uv[0] if single else uv

    def deproject(self, uv, depth, invalid: str = "raise") -> np.ndarray:
        """Camera-frame point(s) of pixel(s) uv (shape (2,) or (N, 2)) at depth(s) along z (m)."""
        uv = np.asarray(uv, dtype=float)
        single = uv.ndim == 1
        uv = np.atleast_2d(uv)
        z = np.broadcast_to(np.asarray(depth, dtype=float), (uv.shape[0],)).copy()
        bad = ~valid_depth(z)
        if np.any(bad):
            if invalid == "raise":
                k = int(np.argmax(bad))
                raise InvalidDepthError(
                    f"deproject: pixel ({uv[k, 0]:.1f}, {uv[k, 1]:.1f}) has invalid depth {z[k]!r} "
                    "(0 = too close or missing, inf = too far, NaN = no data)"
                )
            if invalid != "nan":
                raise ValueError(f"invalid must be 'raise' or 'nan', not {invalid!r}")
            z[bad] = np.nan
        p = np.stack([(uv[:, 0] - self.cx) * z / self.fx, (uv[:, 1] - self.cy) * z / self.fy, z], axis=1)
        return p[0] if single else p

    def in_image(self, uv, margin: float = 0.0) -> np.ndarray:
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        return (
            (uv[:, 0] >= margin) & (uv[:, 0] <= self.width - 1 - margin)
            & (uv[:, 1] >= margin) & (uv[:, 1] <= self.height - 1 - margin)
        )

    def depth_to_points(self, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) depth -> (H, W, 3) camera-frame points (NaN where invalid) and the valid mask."""
        depth = np.asarray(depth, dtype=float).reshape(self.height, self.width)
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        ok = valid_depth(depth)
        z = np.where(ok, depth, np.nan)
        pts = np.stack([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z], axis=-1)
        return pts, ok


def valid_depth(z) -> np.ndarray:
    z = np.asarray(z)
    if z.dtype.kind != "f":  # float32 images are tested as they are (the same answer, no copy)
        z = z.astype(float)
    return np.isfinite(z) & (z > 0)


def polygon_window(corners, shape, pad: int = 0) -> tuple:
    """The filled convex polygon `corners` ((N, 2) pixels, rounded as cv2.fillConvexPoly takes
    them) as a boolean mask over its bounding box grown by `pad` pixels and clipped to an image of
    `shape`, and that window's slices (rows, columns): the same pixels as a full-image mask, without
    a full-image pass per polygon. (None, None) when the polygon lies outside the image."""
    pts = np.round(np.asarray(corners, dtype=float)).astype(np.int32)
    h, w = shape[:2]
    x0, y0 = max(int(pts[:, 0].min()) - pad, 0), max(int(pts[:, 1].min()) - pad, 0)
    x1, y1 = min(int(pts[:, 0].max()) + pad + 1, w), min(int(pts[:, 1].max()) + pad + 1, h)
    if x0 >= x1 or y0 >= y1:
        return None, None
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, pts - np.array([x0, y0], dtype=np.int32), 1)
    return mask, (slice(y0, y1), slice(x0, x1))


@dataclass(frozen=True)
class DepthNoiseModel:
    """RealSense D435-like depth noise.

    sigma(z) = sigma0 + k z^2 (stereo depth error grows with the square of the distance; about
    1 mm at 0.4 m with the defaults); pixels whose depth jumps by more than edge_jump (m) to a
    neighbour go missing with probability edge_dropout (the stereo matcher fails at
    discontinuities); any other pixel goes missing with probability dropout. Missing = 0.
    """

    sigma0: float = 0.0004
    k: float = 0.004
    edge_jump: float = 0.01
    edge_dropout: float = 0.6
    dropout: float = 0.002

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        d = np.array(depth, dtype=np.float32, copy=True)
        ok = valid_depth(d)
        sigma = self.sigma0 + self.k * np.where(ok, d, 0.0) ** 2
        d = np.where(ok, d + rng.standard_normal(d.shape).astype(np.float32) * sigma, d)
        filled = np.where(ok, depth, 0.0)
        jump = np.zeros(d.shape, dtype=bool)
        dv = np.abs(np.diff(filled, axis=0)) > self.edge_jump
        dh = np.abs(np.diff(filled, axis=1)) > self.edge_jump
        jump[1:, :] |= dv
        jump[:-1, :] |= dv
        jump[:, 1:] |= dh
        jump[:, :-1] |= dh
        drop = (jump & (rng.random(d.shape) < self.edge_dropout)) | (rng.random(d.shape) < self.dropout)
        d[drop & ok] = 0.0
        return d


class DepthNoise(LeafSystem):
    """depth_image (ImageDepth32F) -> noisy depth_image; seeded by (seed, time in microseconds)."""

    def __init__(self, width: int, height: int, seed: int = 0, model: DepthNoiseModel | None = None):
        super().__init__()
        self._seed = int(seed)
        self._model = model or DepthNoiseModel()
        blank = ImageDepth32F(width, height)
        self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(blank))
        self.DeclareAbstractOutputPort("depth_image", lambda: AbstractValue.Make(ImageDepth32F(width, height)), self._calc)

    def _calc(self, context, output):
        image = self.get_input_port(0).Eval(context)
        rng = np.random.default_rng([self._seed, int(round(context.get_time() * 1e6))])
        noisy = self._model.apply(np.asarray(image.data)[:, :, 0], rng)
        out = output.get_mutable_value()
        out.mutable_data[:, :, 0] = noisy


class FrameGrabber(LeafSystem):
    """The RealSense handler's image bundle: on the first tick where "trigger" exceeds 0.5 it
    captures the (aligned) RGB and depth images once and holds them, so every later stage reads
    the same frame and the renderer runs once. Outputs the held rgb_image, depth_image, and state
    (0 before the capture, 1 after) and the wall time the capture took (capture_ms)."""

    def __init__(self, width: int, height: int, trigger_period: float = 0.01):
        super().__init__()
        from pydrake.systems.sensors import ImageRgba8U

        self._rgb = self.DeclareAbstractInputPort("rgb_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self._trigger = self.DeclareVectorInputPort("trigger", 1)
        self._frame = self.DeclareAbstractState(AbstractValue.Make(_Frame()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(trigger_period, 0.0, self._update)
        st = {self.all_state_ticket()}
        blank_rgb, blank_depth = ImageRgba8U(width, height), ImageDepth32F(width, height)
        self.DeclareAbstractOutputPort("rgb_image", lambda: AbstractValue.Make(blank_rgb),
                                       lambda c, o: o.set_value(blank_rgb if self._get(c).rgb is None else self._get(c).rgb), prerequisites_of_calc=st)
        self.DeclareAbstractOutputPort("depth_image", lambda: AbstractValue.Make(blank_depth),
                                       lambda c, o: o.set_value(blank_depth if self._get(c).depth is None else self._get(c).depth), prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("state", 1, lambda c, o: o.SetAtIndex(0, 0.0 if self._get(c).rgb is None else 1.0),
                                     prerequisites_of_calc=st)

    def _get(self, context) -> "_Frame":
        return context.get_abstract_state(int(self._frame)).get_value()

    def _update(self, context, state):
        if self._get(context).rgb is not None or self._trigger.Eval(context)[0] <= 0.5:
            return
        import time

        t0 = time.perf_counter()
        frame = _Frame(_copy_image(self._rgb.Eval(context)), _copy_image(self._depth.Eval(context)),
                       (time.perf_counter() - t0) * 1000, context.get_time())
        state.get_mutable_abstract_state(int(self._frame)).set_value(frame)


def _copy_image(img):
    out = type(img)(img.width(), img.height())
    out.mutable_data[:] = img.data
    return out


@dataclass
class _Frame:
    rgb: object = None
    depth: object = None
    capture_ms: float | None = None
    time: float | None = None

    def __bool__(self):
        return True

    def __deepcopy__(self, memo):
        return self  # replaced, never mutated
