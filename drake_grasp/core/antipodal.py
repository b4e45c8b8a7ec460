"""Antipodal parallel-jaw grasps from an object's complete geometry.

A grasp is a pair of surface points p1, p2 whose normals oppose along the closing axis within the
friction cone (half-angle atan(mu)), with a width the gripper's stroke admits. Surfaces come from a
triangle mesh: the tessellated primitives of an ObjectModel (faces inside another primitive of the
same object are not surface) or any closed user mesh. For each sampled point the ray along -n is
cast through the mesh and the first outer-surface exit is the opposite contact.

`grasps_in_world()` then keeps those a gripper approaching along a given direction can execute:
closing axis perpendicular to the approach, fingers (open and at contact) clear of the table and of
every object in the scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_grasp.core import assets
from drake_grasp.core.objects import ObjectModel
from drake_grasp.core.shapes import primitive_mesh

PAIR_MU = 2 * 0.35 * assets.PAD_MU / (0.35 + assets.PAD_MU)  # PLA on the rubber pads
MAX_WIDTH = 2 * assets.GRIPPER_MAX_Q - 0.015  # leave room to open past the object
MIN_WIDTH = 0.006
FINGER_WIDTH = assets.GRIPPER_PAD.size[0]  # across the closing axis (the jaw length in images)
FINGER_THICKNESS = 0.012
FINGERTIP_BEYOND_TCP = 0.015
PALM_BEHIND_TCP = 0.040


@dataclass(frozen=True)
class AntipodalGrasps:
    """Grasps of one object in its frame O: centres, unit closing axes, widths, contact normals."""

    center: np.ndarray  # (N, 3)
    axis: np.ndarray  # (N, 3) from p1 to p2
    width: np.ndarray  # (N,)

    def __len__(self) -> int:
        return len(self.width)

    def transformed(self, X_WO: np.ndarray) -> "AntipodalGrasps":
        R, t = X_WO[:3, :3], X_WO[:3, 3]
        return AntipodalGrasps(self.center @ R.T + t, self.axis @ R.T, self.width)


def object_mesh(model: ObjectModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(V, F, primitive index per face) of the object's primitives; an imported object's own
    surface mesh (one piece) when it has one."""
    if hasattr(model, "triangle_mesh"):  # core.objects.MeshObject
        V, F = model.triangle_mesh()
        return np.asarray(V, float), np.asarray(F), np.zeros(len(F), dtype=int)
    Vs, Fs, idx = [], [], []
    off = 0
    for k, p in enumerate(model.primitives):
        V, F = primitive_mesh(p)
        Vs.append(V)
        Fs.append(F + off)
        idx.append(np.full(len(F), k))
        off += len(V)
    return np.vstack(Vs), np.vstack(Fs), np.concatenate(idx)


def _inside_others(model: ObjectModel, pts: np.ndarray, own: np.ndarray) -> np.ndarray:
    out = np.zeros(len(pts), dtype=bool)
    for k, prim in enumerate(model.primitives):
        out |= prim.contains(pts, -1e-4) & (own != k)
    return out


def _ray_hits(origins, dirs, tri):
    """Möller-Trumbore: t (R, T) of every ray against every triangle (inf where missed)."""
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pvec = np.cross(dirs[:, None, :], e2[None, :, :])
    det = np.einsum("tk,rtk->rt", e1, pvec)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = origins[:, None, :] - v0[None, :, :]
    u = np.einsum("rtk,rtk->rt", tvec, pvec) * inv
    qvec = np.cross(tvec, e1[None, :, :])
    v = np.einsum("rk,rtk->rt", dirs, qvec) * inv
    t = np.einsum("tk,rtk->rt", e2, qvec) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
    return np.where(hit, t, np.inf)


def _exit_faces(model, pts, dirs, t, order, prim, tries: int = 4) -> np.ndarray:
    """(R,) the face each ray leaves the object by, -1 where none: of a ray's `tries` nearest exit
    hits, the first not buried in another primitive; a miss ends the search. Each hit's test runs
    for all rays at once (a Python loop per ray was half of sample_antipodal's time)."""
    n = len(pts)
    out = np.full(n, -1)
    open_ = np.ones(n, dtype=bool)
    for k in range(min(tries, t.shape[1])):
        j = order[:, k]
        tk = t[np.arange(n), j]
        open_ &= np.isfinite(tk)
        rows = np.flatnonzero(open_)
        if not len(rows):
            break
        p2 = pts[rows] + dirs[rows] * tk[rows, None]
        clear = rows[~_inside_others(model, p2, prim[j[rows]])]
        out[clear] = j[clear]
        open_[clear] = False
    return out


def sample_antipodal(
    model: ObjectModel,
    n_samples: int = 400,
    rng: np.random.Generator | None = None,
    mu: float = PAIR_MU,
    max_width: float = MAX_WIDTH,
) -> AntipodalGrasps:
    """Antipodal grasps of `model` in its frame (friction cone, stroke), from n_samples points."""
    rng = rng or np.random.default_rng(0)
    V, F, prim = object_mesh(model)
    tri = V[F]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(normals, axis=1)
    normals = normals / np.maximum(area, 1e-15)[:, None]
    # area-weighted surface samples, dropping those buried inside another primitive
    faces = rng.choice(len(F), size=n_samples * 2, p=area / area.sum())
    r1, r2 = rng.random(len(faces)), rng.random(len(faces))
    s = np.sqrt(r1)
    pts = (1 - s)[:, None] * tri[faces, 0] + (s * (1 - r2))[:, None] * tri[faces, 1] + (s * r2)[:, None] * tri[faces, 2]
    keep = ~_inside_others(model, pts, prim[faces])
    pts, faces = pts[keep][:n_samples], faces[keep][:n_samples]
    n1 = normals[faces]
    dirs = -n1
    # in chunks of rays: R x T intermediate arrays stay small for dense sampling of big meshes
    step = max(1, 2_000_000 // max(len(tri), 1))
    t = np.concatenate([_ray_hits(pts[k : k + step] + dirs[k : k + step] * 1e-5, dirs[k : k + step], tri)
                        for k in range(0, len(pts), step)]) if len(pts) else np.zeros((0, len(tri)))
    # an exit hit: the face normal points along the ray and the hit is on the outer surface
    exits = np.einsum("tk,rk->rt", normals, dirs) > 0
    t = np.where(exits, t, np.inf)
    centers, axes, widths = [], [], []
    cos_cone = math.cos(math.atan(mu))
    order = np.argsort(t, axis=1)
    for i, j in enumerate(_exit_faces(model, pts, dirs, t, order, prim)):
        if j < 0:
            continue
        w = t[i, j]
        p2 = pts[i] + dirs[i] * w
        if MIN_WIDTH <= w <= max_width and normals[j] @ dirs[i] >= cos_cone:
            centers.append((pts[i] + p2) / 2)
            axes.append(dirs[i])
            widths.append(w)
    if not centers:
        return AntipodalGrasps(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    # The contact normals are face normals here, so the closing axis is -n1: within the cone by
    # construction on p1's side; p2's side was checked above.
    return AntipodalGrasps(np.array(centers), np.array(axes), np.array(widths))


_FINGER_GRID: dict = {}


def _finger_grid(n: int) -> np.ndarray:
    """(side, across-thickness, along-width, along-approach) coefficients of the finger samples."""
    if n not in _FINGER_GRID:
        g = np.array([(side, da, db, dz)
                      for side in (-1.0, 1.0)
                      for da in np.linspace(0, FINGER_THICKNESS, 3)
                      for db in np.linspace(-FINGER_WIDTH / 2, FINGER_WIDTH / 2, n)
                      for dz in np.linspace(-PALM_BEHIND_TCP * 0.5, FINGERTIP_BEYOND_TCP, n + 1)])
        _FINGER_GRID[n] = g
    return _FINGER_GRID[n]


def finger_points(center, axis, approach, half_open: float, n: int = 4) -> np.ndarray:
    """Sample points filling both finger boxes for a grasp (world frame)."""
    b = np.cross(approach, axis)
    g = _finger_grid(n)
    return (np.asarray(center) + (g[:, :1] * (half_open + g[:, 1:2])) * axis + g[:, 2:3] * b
            + g[:, 3:4] * np.asarray(approach))


def grasps_in_world(
    grasps_W: AntipodalGrasps,
    approach_of,  # callable(centers (N, 3)) -> unit approach directions (N, 3)
    scene: list[tuple[ObjectModel, np.ndarray]],  # (model, X_WO 4x4) for every object present
    max_axis_tilt_deg: float = 15.0,
    table_z: float = 0.0,
    prepare=None,
    fingers_free=None,
) -> np.ndarray:
    """Indices of world grasps executable along their approach: axis perpendicular to the approach
    (within max_axis_tilt_deg), open and closing fingers clear of the table and of all objects.
    prepare(scene) -> the objects as `fingers_free` reads them, and fingers_free(tcp, axis, approach,
    width, objects, table_z) -> bool mask: the finger test (default: every object, X_OW each); a
    caller may pass a faster one with the same result (niryo.dataset's culled test)."""
    if len(grasps_W) == 0:
        return np.zeros(0, dtype=int)
    d = approach_of(grasps_W.center)
    tilt = np.abs(np.einsum("ij,ij->i", grasps_W.axis, d))
    ok = tilt <= math.sin(math.radians(max_axis_tilt_deg))
    idx = np.nonzero(ok)[0]
    if len(idx) == 0:
        return np.zeros(0, dtype=int)
    inv = prepare(scene) if prepare is not None else [(m, np.linalg.inv(X)) for m, X in scene]
    fingers_free = fingers_free or _fingers_free_batch
    dd = d[idx]
    a = grasps_W.axis[idx] - np.einsum("ij,ij->i", grasps_W.axis[idx], dd)[:, None] * dd
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    free = np.zeros(len(idx), dtype=bool)
    # The pads span +-15 mm about the TCP: the TCP may stop up to 12 mm short of the contact
    # centre along the approach (thin objects lying on the table need that).
    for shift in TCP_SHIFTS:
        todo = ~free
        if not todo.any():
            break
        tcp = grasps_W.center[idx[todo]] - shift * dd[todo]
        free[np.nonzero(todo)[0][fingers_free(tcp, a[todo], dd[todo], grasps_W.width[idx[todo]], inv, table_z)]] = True
    return idx[free]


TCP_SHIFTS = (0.0, 0.006, 0.012)


def _fingers_free_batch(tcp, a, d, width, inv, table_z) -> np.ndarray:
    """(N,) whether the open and the closing fingers of each grasp are clear (vectorised)."""
    g = _finger_grid(4)
    b = np.cross(d, a)
    ok = np.ones(len(tcp), dtype=bool)
    for extra in (0.003, 0.012):
        half_open = width / 2 + extra
        # (N, M, 3): every finger sample of every grasp
        P = (tcp[:, None, :] + (g[None, :, 0] * (half_open[:, None] + g[None, :, 1]))[..., None] * a[:, None, :]
             + g[None, :, 2, None] * b[:, None, :] + g[None, :, 3, None] * d[:, None, :])
        ok &= ~np.any(P[..., 2] < table_z + 0.001, axis=1)
        flat = P.reshape(-1, 3)
        for m, Xinv in inv:
            inside = m.contains(flat @ Xinv[:3, :3].T + Xinv[:3, 3]).reshape(P.shape[:2])
            ok &= ~inside.any(axis=1)
    return ok
