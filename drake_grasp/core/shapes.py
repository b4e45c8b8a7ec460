"""Procedurally generated graspable shapes (for training data), and triangle meshes of primitives.

`procedural_shapes(per_category, seed)` makes ObjectModels in eight categories (box, cylinder,
capsule, ellipsoid, l_block, t_block, dumbbell, arc), sized so that some horizontal extent fits the
gripper. `split_shapes()` holds out every fifth shape of each category for object-wise evaluation.
`primitive_mesh()` tessellates a primitive with outward normals (used by the antipodal sampler).
"""

from __future__ import annotations

import math

import numpy as np

from drake_grasp.core.objects import ObjectModel, Primitive, RestPose

CATEGORIES = ("box", "cylinder", "capsule", "ellipsoid", "l_block", "t_block", "dumbbell", "arc")
_COLOURS = (
    (0.85, 0.15, 0.12), (0.95, 0.75, 0.10), (0.15, 0.60, 0.25), (0.10, 0.35, 0.80), (0.55, 0.20, 0.65),
    (0.95, 0.45, 0.10), (0.20, 0.20, 0.22), (0.90, 0.90, 0.88), (0.10, 0.55, 0.60), (0.60, 0.40, 0.25),
)
HALF_PI = math.pi / 2


def _shape(category: str, rng: np.random.Generator) -> tuple[Primitive, ...]:
    u = rng.uniform
    if category == "box":
        return (Primitive("box", (u(0.025, 0.06), u(0.025, 0.06), u(0.02, 0.08))),)
    if category == "cylinder":
        return (Primitive("cylinder", (u(0.012, 0.032), u(0.03, 0.11))),)
    if category == "capsule":
        return (Primitive("capsule", (u(0.012, 0.025), u(0.02, 0.08)), rpy=(0, HALF_PI, 0)),)
    if category == "ellipsoid":
        return (Primitive("ellipsoid", (u(0.015, 0.045), u(0.012, 0.03), u(0.012, 0.03))),)
    if category == "l_block":
        a, t, h = u(0.06, 0.10), u(0.018, 0.03), u(0.02, 0.04)
        return (
            Primitive("box", (a, t, h), (a / 2 - t / 2, 0, 0)),
            Primitive("box", (t, a * u(0.6, 1.0), h), (0, a * 0.4 - t / 2, 0)),
        )
    if category == "t_block":
        a, t, h = u(0.06, 0.10), u(0.018, 0.03), u(0.02, 0.04)
        stem = a * u(0.5, 0.9)
        return (
            Primitive("box", (a, t, h)),
            Primitive("box", (t, stem, h), (0, -stem / 2 - t / 2 + 0.001, 0)),
        )
    if category == "dumbbell":
        r, length, R = u(0.008, 0.014), u(0.05, 0.09), u(0.018, 0.028)
        return (
            Primitive("cylinder", (r, length), rpy=(0, HALF_PI, 0)),
            Primitive("sphere", (R,), (-length / 2, 0, 0)),
            Primitive("sphere", (R,), (length / 2, 0, 0)),
        )
    if category == "arc":
        R, half, r = u(0.06, 0.12), u(0.4, 0.9), u(0.010, 0.02)
        prims = []
        n = 5
        angles = np.linspace(-half, half, n + 1)
        pts = np.stack([R * np.cos(angles) - R, R * np.sin(angles), 0 * angles], axis=1)
        for k in range(n):
            a, b = pts[k], pts[k + 1]
            d = b - a
            prims.append(Primitive("capsule", (r, float(np.linalg.norm(d))), tuple(((a + b) / 2).tolist()),
                                   (0.0, HALF_PI, math.atan2(d[1], d[0]))))
        return tuple(prims)
    raise ValueError(f"unknown shape category {category!r}; choose one of {CATEGORIES}")


def procedural_shapes(per_category: int = 8, seed: int = 0) -> list[ObjectModel]:
    """per_category shapes of each category (8 x 8 = 64 by default); the same seed, the same shapes."""
    rng = np.random.default_rng(seed)
    out = []
    for cat in CATEGORIES:
        for k in range(per_category):
            prims = _shape(cat, rng)
            colour = _COLOURS[int(rng.integers(len(_COLOURS)))]
            out.append(
                ObjectModel(
                    name=f"{cat}_{k:02d}",
                    primitives=prims,
                    rest_poses=(RestPose("rest"),),
                    grasp_sites=(),
                    rgba=(*colour, 1.0),
                    resolution=0.008,
                )
            )
    return out


def split_shapes(shapes: list[ObjectModel]) -> tuple[list[ObjectModel], list[ObjectModel]]:
    """(train, held_out): every fifth shape of each category is held out (unseen shapes)."""
    train, held = [], []
    for s in shapes:
        k = int(s.name.rsplit("_", 1)[1])
        (held if k % 5 == 4 else train).append(s)
    return train, held


# ---- tessellation ------------------------------------------------------------------------------
def _uv_sphere(a, b, c, n_u=24, n_v=12, z_offset=(0.0, 0.0)):
    """Ellipsoid (or sphere, or capsule halves via z_offset) with outward normals."""
    V = []
    for j in range(n_v + 1):
        v = math.pi * j / n_v - math.pi / 2
        for i in range(n_u):
            uu = 2 * math.pi * i / n_u
            x, y, z = a * math.cos(v) * math.cos(uu), b * math.cos(v) * math.sin(uu), c * math.sin(v)
            z += z_offset[1] if v > 0 else (z_offset[0] if v < 0 else 0.0)
            V.append((x, y, z))
    F = []
    for j in range(n_v):
        for i in range(n_u):
            a0, a1 = j * n_u + i, j * n_u + (i + 1) % n_u
            b0, b1 = (j + 1) * n_u + i, (j + 1) * n_u + (i + 1) % n_u
            F += [(a0, a1, b1), (a0, b1, b0)]
    return np.array(V), np.array(F)


def _cylinder(r, length, n=32):
    V = []
    for z in (-length / 2, length / 2):
        for i in range(n):
            a = 2 * math.pi * i / n
            V.append((r * math.cos(a), r * math.sin(a), z))
    V += [(0, 0, -length / 2), (0, 0, length / 2)]
    F = []
    for i in range(n):
        j = (i + 1) % n
        F += [(i, j, n + j), (i, n + j, n + i)]
        F += [(2 * n, j, i), (2 * n + 1, n + i, n + j)]
    return np.array(V), np.array(F)


def _box(size):
    hx, hy, hz = (s / 2 for s in size)
    V = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    F = []
    for a, b, c, d in quads:
        F += [(a, b, c), (a, c, d)]
    return V, np.array(F)


def primitive_mesh(p: Primitive) -> tuple[np.ndarray, np.ndarray]:
    """(V, F) in the object frame with outward winding (checked against the primitive's centre)."""
    if p.kind == "box":
        V, F = _box(p.size)
    elif p.kind == "cylinder":
        V, F = _cylinder(*p.size)
    elif p.kind == "sphere":
        r = p.size[0]
        V, F = _uv_sphere(r, r, r)
    elif p.kind == "ellipsoid":
        V, F = _uv_sphere(*p.size)
    elif p.kind == "capsule":
        r, length = p.size
        V, F = _uv_sphere(r, r, r, z_offset=(-length / 2, length / 2))
    else:
        raise ValueError(p.kind)
    # Orient every face outwards from the primitive's centre (all are star-shaped about it).
    tri = V[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", n, tri.mean(axis=1)) < 0
    F = F.copy()
    F[flip] = F[flip][:, [0, 2, 1]]
    X = p.X()
    return V @ X[:3, :3].T + X[:3, 3], F
