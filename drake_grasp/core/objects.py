"""The YCB-like test objects of the Niryo protocol: geometry, mass, rest poses and grasp sites.

Every object is 3D-printed PLA in the source (smooth, low friction). Here each one is a set of
collision primitives (compliant hydroelastic), a visual mesh the project generates, a list of rest
poses (the protocol's "object poses") and a list of grasp sites: the stand-in for a grasp detector
until the networks exist. `objects_sdf()` writes the SDF models in sdf/objects/ from this file.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

# PLA is 1240 kg/m^3 solid; FDM prints at ~50% infill weigh about half that.
PLA_DENSITY = 1240.0
PLA_INFILL = 0.5
PLA_MU = 0.35  # dynamic friction of smooth printed PLA (pair with rubber pads ~0.5)


@dataclass(frozen=True)
class Primitive:
    """One collision (and inertia) primitive in the object frame O.

    kind: "box" (size = x, y, z), "cylinder" (size = radius, length; axis z),
    "sphere" (size = radius,), "capsule" (size = radius, length; axis z),
    "ellipsoid" (size = semi-axes a, b, c).
    """

    kind: str
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def volume(self) -> float:
        if self.kind == "box":
            return float(np.prod(self.size))
        if self.kind == "cylinder":
            r, length = self.size
            return math.pi * r * r * length
        if self.kind == "sphere":
            return 4.0 / 3.0 * math.pi * self.size[0] ** 3
        if self.kind == "capsule":
            r, length = self.size
            return math.pi * r * r * length + 4.0 / 3.0 * math.pi * r**3
        if self.kind == "ellipsoid":
            return 4.0 / 3.0 * math.pi * float(np.prod(self.size))
        raise ValueError(f"unknown primitive kind {self.kind!r}")

    def X(self) -> np.ndarray:
        """4x4 pose of the primitive in the object frame."""
        X = np.eye(4)
        X[:3, :3] = _rpy_matrix(self.rpy)
        X[:3, 3] = self.xyz
        return X

    def contains(self, p_O: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which of the (N, 3) object-frame points lie inside the primitive grown by `margin`."""
        R, t = _rpy_matrix(self.rpy), np.asarray(self.xyz)
        q = (np.atleast_2d(p_O) - t) @ R  # into the primitive frame
        if self.kind == "box":
            return np.all(np.abs(q) <= np.asarray(self.size) / 2 + margin, axis=1)
        if self.kind == "sphere":
            return np.linalg.norm(q, axis=1) <= self.size[0] + margin
        if self.kind == "cylinder":
            r, length = self.size
            return (np.linalg.norm(q[:, :2], axis=1) <= r + margin) & (np.abs(q[:, 2]) <= length / 2 + margin)
        if self.kind == "capsule":
            r, length = self.size
            z = np.clip(q[:, 2], -length / 2, length / 2)
            return np.linalg.norm(q - np.stack([0 * z, 0 * z, z], axis=1), axis=1) <= r + margin
        if self.kind == "ellipsoid":
            a = np.asarray(self.size) + margin
            return np.sum((q / a) ** 2, axis=1) <= 1.0
        raise ValueError(self.kind)

    def scaled(self, k: float) -> "Primitive":
        return Primitive(self.kind, tuple(v * k for v in self.size), tuple(v * k for v in self.xyz), self.rpy)

    def surface_points(self, n: int = 12) -> np.ndarray:
        """Points on the primitive's surface in the object frame (for support queries)."""
        pts = []
        if self.kind == "box":
            hx, hy, hz = (s / 2 for s in self.size)
            for sx in (-1, 1):
                for sy in (-1, 1):
                    for sz in (-1, 1):
                        pts.append((sx * hx, sy * hy, sz * hz))
        elif self.kind == "ellipsoid":
            a, b, c = self.size
            for i in range(n):
                u = 2 * math.pi * i / n
                for j in range(1, n):
                    v = math.pi * j / n - math.pi / 2
                    pts.append((a * math.cos(v) * math.cos(u), b * math.cos(v) * math.sin(u), c * math.sin(v)))
            pts += [(0, 0, c), (0, 0, -c)]
        else:
            r = self.size[0]
            half = self.size[1] / 2 if self.kind in ("cylinder", "capsule") else 0.0
            for i in range(n):
                a = 2 * math.pi * i / n
                for z in {-half, half}:
                    pts.append((r * math.cos(a), r * math.sin(a), z))
            if self.kind in ("sphere", "capsule"):
                for i in range(n):
                    a = 2 * math.pi * i / n
                    for j in range(1, n // 2):
                        b = math.pi * j / (n // 2) - math.pi / 2
                        z = r * math.sin(b)
                        z += half if z > 0 else -half
                        pts.append((r * math.cos(b) * math.cos(a), r * math.cos(b) * math.sin(a), z))
                pts += [(0, 0, half + r), (0, 0, -half - r)]
        p = np.asarray(pts, dtype=float)
        return p @ _rpy_matrix(self.rpy).T + np.asarray(self.xyz)


@dataclass(frozen=True)
class RestPose:
    """A protocol pose: how the object rests (rpy of O in a yaw-free table frame) and its yaw.

    dxy: offset of the object from the workspace centre, metres.
    """

    name: str
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    dxy: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class GraspSite:
    """A known parallel-jaw grasp on the object: TCP point and closing axis in O, jaw width (m)."""

    p_O: tuple[float, float, float]
    axis_O: tuple[float, float, float]
    width: float


@dataclass(frozen=True)
class ObjectModel:
    name: str
    primitives: tuple[Primitive, ...]
    rest_poses: tuple[RestPose, ...]
    grasp_sites: tuple[GraspSite, ...]
    rgba: tuple[float, float, float, float]
    mesh: str = ""  # visual mesh file name in sdf/objects/ ("" = primitives are drawn)
    density: float = PLA_DENSITY * PLA_INFILL
    mu: float = PLA_MU
    # Hydroelastic mesh resolution (m). A coarse sphere is a polyhedron that tips off its vertex
    # and rolls away: 5 mm keeps round objects still; the banana's capsules tolerate 8 mm.
    resolution: float = 0.005

    def mass(self) -> float:
        return self.density * sum(p.volume() for p in self.primitives)

    def contains(self, p_O: np.ndarray, margin: float = 0.0) -> np.ndarray:
        p = np.atleast_2d(p_O)
        inside = np.zeros(len(p), dtype=bool)
        for prim in self.primitives:
            inside |= prim.contains(p, margin)
        return inside

    def scaled(self, k: float, name: str | None = None) -> "ObjectModel":
        """The same shape k times bigger (rest poses and grasp sites scaled along)."""
        return dataclasses.replace(
            self,
            name=name or self.name,
            primitives=tuple(p.scaled(k) for p in self.primitives),
            rest_poses=tuple(dataclasses.replace(r, dxy=(r.dxy[0] * k, r.dxy[1] * k)) for r in self.rest_poses),
            grasp_sites=tuple(GraspSite(tuple(v * k for v in g.p_O), g.axis_O, g.width * k) for g in self.grasp_sites),
            mesh="" if k != 1.0 else self.mesh,
        )

    def surface_points(self) -> np.ndarray:
        return np.vstack([p.surface_points() for p in self.primitives])

    def rest_pose(self, key: int | str) -> RestPose:
        """A rest pose by index or by name; raises ValueError naming the valid choices."""
        names = [p.name for p in self.rest_poses]
        if isinstance(key, int) or (isinstance(key, str) and key.isdigit()):
            k = int(key)
            if not 0 <= k < len(self.rest_poses):
                raise ValueError(
                    f"object {self.name!r} has poses 0..{len(self.rest_poses) - 1} ({', '.join(names)}), not {k}"
                )
            return self.rest_poses[k]
        for p in self.rest_poses:
            if p.name == key:
                return p
        raise ValueError(f"object {self.name!r} has no pose {key!r}; choose one of {names}")

    def rest_height(self, rpy: Sequence[float]) -> float:
        """Height of O above the table when the object rests with orientation rpy (yaw-free)."""
        pts = self.surface_points() @ _rpy_matrix(rpy).T
        return float(-pts[:, 2].min())


def _rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


# ----------------------------------------------------------------------------------------------
# Banana: a tapered tube along a circular arc in the O x-y plane; collision = a chain of capsules.
BANANA_ARC_RADIUS = 0.10
BANANA_HALF_ANGLE = math.radians(40.0)
BANANA_TUBE_RADIUS = 0.017


def banana_centerline(s: np.ndarray) -> np.ndarray:
    """Centre-line points for s in [-1, 1]; the arc's middle is at O, bulging towards +x."""
    a = np.asarray(s) * BANANA_HALF_ANGLE
    x = BANANA_ARC_RADIUS * np.cos(a) - BANANA_ARC_RADIUS
    y = BANANA_ARC_RADIUS * np.sin(a)
    return np.stack([x, y, np.zeros_like(x)], axis=-1)


def banana_radius(s: np.ndarray) -> np.ndarray:
    return BANANA_TUBE_RADIUS * np.sqrt(np.clip(1.0 - np.abs(np.asarray(s)) ** 6, 0.0, 1.0)) + 1e-4


def _banana_primitives(segments: int = 6) -> tuple[Primitive, ...]:
    prims = []
    s = np.linspace(-0.92, 0.92, segments + 1)
    c = banana_centerline(s)
    for k in range(segments):
        a, b = c[k], c[k + 1]
        mid = (a + b) / 2
        d = b - a
        length = float(np.linalg.norm(d))
        r = float(banana_radius(np.array([(s[k] + s[k + 1]) / 2]))[0]) * 0.97
        yaw = math.atan2(d[1], d[0])
        # capsule axis z -> segment direction (in the x-y plane): pitch 90 deg then yaw
        prims.append(Primitive("capsule", (r, length), tuple(mid.tolist()), (0.0, math.pi / 2, yaw)))
    return tuple(prims)


# Drill (scaled YCB power drill): body along x, chuck in front, handle below, battery pack at the
# bottom. O is at the centre of the battery's bottom face; standing, the drill rests on it.
DRILL_BATTERY = (0.060, 0.050, 0.022)
DRILL_HANDLE = (0.032, 0.026, 0.070)
DRILL_BODY_R, DRILL_BODY_L = 0.021, 0.110
DRILL_CHUCK_R, DRILL_CHUCK_L = 0.011, 0.030


def _drill_primitives() -> tuple[Primitive, ...]:
    bz = DRILL_BATTERY[2]
    hz = DRILL_HANDLE[2]
    body_z = bz + hz + DRILL_BODY_R - 0.004
    return (
        Primitive("box", DRILL_BATTERY, (0.0, 0.0, bz / 2)),
        Primitive("box", DRILL_HANDLE, (0.0, 0.0, bz + hz / 2)),
        Primitive("cylinder", (DRILL_BODY_R, DRILL_BODY_L), (0.030, 0.0, body_z), (0.0, math.pi / 2, 0.0)),
        Primitive(
            "cylinder",
            (DRILL_CHUCK_R, DRILL_CHUCK_L),
            (0.030 + DRILL_BODY_L / 2 + DRILL_CHUCK_L / 2, 0.0, body_z),
            (0.0, math.pi / 2, 0.0),
        ),
    )


def _drill_body_z() -> float:
    return DRILL_BATTERY[2] + DRILL_HANDLE[2] + DRILL_BODY_R - 0.004


HALF_PI = math.pi / 2

CATALOGUE: dict[str, ObjectModel] = {
    "cube": ObjectModel(
        name="cube",
        primitives=(Primitive("box", (0.05, 0.05, 0.05)),),
        rest_poses=(
            RestPose("flat"),
            RestPose("rotated", yaw_deg=30.0),
            RestPose("offset", yaw_deg=-20.0, dxy=(0.03, -0.03)),
        ),
        grasp_sites=(
            GraspSite((0, 0, 0), (1, 0, 0), 0.05),
            GraspSite((0, 0, 0), (0, 1, 0), 0.05),
            GraspSite((0, 0, 0), (0, 0, 1), 0.05),
        ),
        rgba=(0.85, 0.15, 0.12, 1.0),
    ),
    "cylinder": ObjectModel(
        name="cylinder",
        primitives=(Primitive("cylinder", (0.03, 0.07)),),
        rest_poses=(
            RestPose("standing"),
            RestPose("lying", rpy=(HALF_PI, 0.0, 0.0)),
            RestPose("lying_rotated", rpy=(HALF_PI, 0.0, 0.0), yaw_deg=45.0),
        ),
        grasp_sites=(
            GraspSite((0, 0, 0), (1, 0, 0), 0.06),
            GraspSite((0, 0, 0), (0, 1, 0), 0.06),
            GraspSite((0, 0, 0), (0.7071, 0.7071, 0), 0.06),
            GraspSite((0, 0, 0), (0.7071, -0.7071, 0), 0.06),
        ),
        rgba=(0.95, 0.75, 0.10, 1.0),
    ),
    "sphere": ObjectModel(
        name="sphere",
        # A printed sphere keeps a small flat where it met the print bed (2 cm across). Without it
        # the tessellated contact mesh balances on a vertex, tips off and rolls away by itself.
        primitives=(
            Primitive("sphere", (0.025,)),
            Primitive("cylinder", (0.010, 0.004), (0.0, 0.0, -0.025 + 0.0018)),
        ),
        rest_poses=(
            RestPose("centre"),
            RestPose("offset", dxy=(-0.03, 0.03)),
            RestPose("corner", dxy=(0.045, 0.045)),
        ),
        grasp_sites=(
            GraspSite((0, 0, 0), (1, 0, 0), 0.05),
            GraspSite((0, 0, 0), (0, 1, 0), 0.05),
            GraspSite((0, 0, 0), (0, 0, 1), 0.05),
        ),
        rgba=(0.15, 0.60, 0.25, 1.0),
    ),
    "banana": ObjectModel(
        name="banana",
        primitives=_banana_primitives(),
        rest_poses=(
            RestPose("lying"),
            RestPose("lying_rotated", yaw_deg=60.0),
            RestPose("flipped", rpy=(math.pi, 0.0, 0.0), yaw_deg=-30.0),
        ),
        # Across the tube at the middle of the arc: the closing axis is the arc's radial direction.
        grasp_sites=(
            GraspSite((0, 0, 0), (1, 0, 0), 2 * BANANA_TUBE_RADIUS),
            GraspSite(tuple(banana_centerline(np.array([0.3]))[0].tolist()), (math.cos(0.3 * BANANA_HALF_ANGLE), math.sin(0.3 * BANANA_HALF_ANGLE), 0), 2 * BANANA_TUBE_RADIUS),
        ),
        rgba=(0.95, 0.85, 0.25, 1.0),
        mesh="banana.obj",
        resolution=0.008,
    ),
    "drill": ObjectModel(
        name="drill",
        primitives=_drill_primitives(),
        rest_poses=(
            RestPose("standing", yaw_deg=90.0),
            RestPose("lying", rpy=(HALF_PI, 0.0, 0.0)),
            RestPose("lying_rotated", rpy=(HALF_PI, 0.0, 0.0), yaw_deg=40.0),
        ),
        grasp_sites=(
            # across the body, standing: closing along O y
            GraspSite((0.030, 0, _drill_body_z()), (0, 1, 0), 2 * DRILL_BODY_R),
            # across the handle's thickness (O y): the grasp for the drill lying on its side
            GraspSite((0.0, 0, DRILL_BATTERY[2] + DRILL_HANDLE[2] * 0.55), (1, 0, 0), DRILL_HANDLE[0]),
            GraspSite((0.030, 0, _drill_body_z()), (0, 0, 1), 2 * DRILL_BODY_R),
        ),
        rgba=(0.10, 0.55, 0.60, 1.0),
        mesh="drill.obj",
    ),
}

OBJECT_NAMES = tuple(CATALOGUE)


def get_object(name: str) -> ObjectModel:
    """A catalogue object, or an imported one of the object library (core.library) by its name."""
    if name in CATALOGUE:
        return CATALOGUE[name]
    model = find_imported(name) if name and "/" not in name and not name.startswith(".") else None
    if model is None:
        raise ValueError(f"unknown object {name!r}; the catalogue has {list(CATALOGUE)} and the object library "
                         f"({objects_dir()}) has no such entry (`drake-grasp object list`)")
    return model



# ----------------------------------------------------------------------------------------------
# Objects from files (core.mesh_import makes them; core.library keeps them). An imported object is
# a folder: meta.json (mass, inertia, rest poses, grasp sites, source hash), arrays.npz (its
# surface mesh, the convex pieces of its collision model as half-space sets, hull points) and the
# SDF with its meshes. Loading one needs neither trimesh nor the importer.
ENV_OBJECTS_DIR = "DRAKE_GRASP_OBJECTS"
DEFAULT_OBJECTS_DIR = "~/.drake_grasp/objects"
CACHE_SUBDIR = ".cache"  # imports of files named directly (scenario `file:`, a path for --object)


def objects_dir(path: str | None = None) -> "Path":
    """The object library's folder: `path`, else $DRAKE_GRASP_OBJECTS, else ~/.drake_grasp/objects."""
    import os
    from pathlib import Path

    return Path(path or os.environ.get(ENV_OBJECTS_DIR) or DEFAULT_OBJECTS_DIR).expanduser()


@dataclass(frozen=True)
class MeshObject(ObjectModel):
    """An object imported from a mesh or SDF/URDF file (its frame O at its centre of mass).

    There are no primitives: containment is the union of the collision model's convex pieces,
    support points are its convex hull's vertices, the antipodal ground truth uses its surface mesh."""

    entry: str = ""  # the folder it was loaded from
    sha256: str = ""  # of the source file(s) and import options
    source: str = ""  # the file it was imported from
    mass_kg: float = 0.0
    com_O: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, ...] = ()  # ixx iyy izz ixy ixz iyz about the COM, in O
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)  # bounding box, m
    vertices: np.ndarray = dataclasses.field(default=None, compare=False, repr=False)
    faces: np.ndarray = dataclasses.field(default=None, compare=False, repr=False)
    hull_points: np.ndarray = dataclasses.field(default=None, compare=False, repr=False)
    planes: np.ndarray = dataclasses.field(default=None, compare=False, repr=False)  # (P, 4): n . p <= d
    plane_piece: np.ndarray = dataclasses.field(default=None, compare=False, repr=False)  # (P,) piece index
    piece_vertices: tuple = dataclasses.field(default=(), compare=False, repr=False)  # per piece (V_k, 3)

    def mass(self) -> float:
        return self.mass_kg

    def contains(self, p_O: np.ndarray, margin: float = 0.0) -> np.ndarray:
        p = np.atleast_2d(np.asarray(p_O, dtype=float))
        inside = np.zeros(len(p), dtype=bool)
        for k, (planes, lo, hi) in enumerate(self._pieces()):
            near = np.nonzero(np.all((p >= lo - margin) & (p <= hi + margin), axis=1) & ~inside)[0]
            if len(near):  # only points in the piece's box are tested against its planes
                inside[near] = np.all(p[near] @ planes[:, :3].T - planes[:, 3] <= margin, axis=1)
        return inside

    def _pieces(self):
        cache = self.__dict__.get("_piece_cache")
        if cache is None:
            cache = []
            for k in range(int(self.plane_piece.max()) + 1):
                pl = self.planes[self.plane_piece == k]
                cache.append(np.unique(np.round(pl, 9), axis=0))  # a hull's coplanar triangles: one plane
            verts = self.piece_vertices
            cache = [(pl, verts[k].min(axis=0), verts[k].max(axis=0)) for k, pl in enumerate(cache)]
            object.__setattr__(self, "_piece_cache", cache)
        return cache

    def surface_points(self) -> np.ndarray:
        return self.hull_points

    def triangle_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(V, F) of the complete surface mesh in O (outward winding)."""
        return self.vertices, self.faces

    def scaled(self, k: float, name: str | None = None) -> "ObjectModel":
        if k == 1.0:
            return self if name is None else dataclasses.replace(self, name=name)
        raise ValueError(f"object {self.name!r} is imported from a file: re-import it with --scale to resize it")

    def sdf_text(self) -> str:
        """Its SDF with the mesh URIs made absolute (so it can be parsed from a string)."""
        from pathlib import Path

        text = (Path(self.entry) / "model.sdf").read_text()
        return text.replace("<uri>", f"<uri>file://{Path(self.entry).resolve()}/")

    def sdf_file(self) -> str:
        from pathlib import Path

        return str(Path(self.entry) / "model.sdf")


_LOADED: dict = {}


def load_mesh_object(entry) -> MeshObject:
    """An imported object from its folder (cached per folder and meta.json's modification time)."""
    import json
    from pathlib import Path

    entry = Path(entry)
    meta_path = entry / "meta.json"
    key = (str(entry.resolve()), meta_path.stat().st_mtime_ns)
    if key in _LOADED:
        return _LOADED[key]
    meta = json.loads(meta_path.read_text())
    arr = np.load(entry / "arrays.npz")
    model = MeshObject(
        name=meta["name"], primitives=(),
        rest_poses=tuple(RestPose(p["name"], tuple(p["rpy"]), float(p.get("yaw_deg", 0.0)),
                                  tuple(p.get("dxy", (0.0, 0.0)))) for p in meta["rest_poses"]),
        grasp_sites=tuple(GraspSite(tuple(g["p_O"]), tuple(g["axis_O"]), float(g["width"])) for g in meta["grasp_sites"]),
        rgba=tuple(meta["rgba"]), density=float(meta["density"]), mu=float(meta["mu"]),
        resolution=float(meta.get("resolution", 0.005)), entry=str(entry), sha256=meta["sha256"],
        source=meta.get("source", ""), mass_kg=float(meta["mass_kg"]), com_O=tuple(meta.get("com_O", (0, 0, 0))),
        inertia=tuple(meta["inertia"]), size=tuple(meta["size"]),
        vertices=arr["vertices"], faces=arr["faces"], hull_points=arr["hull_points"], planes=arr["planes"],
        plane_piece=arr["plane_piece"],
        piece_vertices=tuple(arr[f"piece_{k}"] for k in range(int(arr["plane_piece"].max()) + 1)),
    )
    _LOADED[key] = model
    return model


def find_imported(name: str, library: str | None = None):
    """The imported object called `name` in the library (or its cache of direct file imports), or None."""
    root = objects_dir(library)
    for entry in (root / name, root / CACHE_SUBDIR / name):
        if (entry / "meta.json").is_file():
            return load_mesh_object(entry)
    return None
