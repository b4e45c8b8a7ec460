"""Writes every model in sdf/: the Niryo One arm, the parallel-jaw gripper, the table, the workspace
square, the ArUco marker plate and the five test objects (SDF plus generated OBJ meshes/texture).

The generated files are committed; `python -m drake_grasp.core.assets [--check]` rewrites them (or checks
they are current). Masses and inertias are computed here from the primitives, so they stay
consistent with the geometry.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from drake_grasp.core import objects as obj
from drake_grasp.core.objects import Primitive

SDF_DIR = Path(__file__).resolve().parents[2] / "sdf"
PACKAGE = "drake_grasp"

# ---- Niryo One (REFERENCE_FACTS: niryo_one_description v2) ----------------------------------
# (name, parent, xyz, rpy, lower, upper, velocity rad/s, effort N m)
NIRYO_JOINTS = (
    ("joint_1", "base_link", "shoulder_link", (0, 0, 0.103), (0, 0, 0), -3.05433, 3.05433, 2.2, 10.0),
    ("joint_2", "shoulder_link", "arm_link", (0, 0, 0.080), (math.pi / 2, -math.pi / 2, 0), -1.5708, 0.640187, 2.0, 10.0),
    ("joint_3", "arm_link", "elbow_link", (0.210, 0, 0), (0, 0, -math.pi / 2), -1.397485, 1.5708, 2.0, 8.0),
    ("joint_4", "elbow_link", "forearm_link", (0.0415, 0.030, 0), (0, math.pi / 2, 0), -3.05433, 3.05433, 2.0, 5.0),
    ("joint_5", "forearm_link", "wrist_link", (0, 0, 0.180), (0, -math.pi / 2, 0), -1.74533, 1.91986, 2.5, 5.0),
    ("joint_6", "wrist_link", "hand_link", (0.0164, -0.0055, 0), (0, math.pi / 2, 0), -2.57436, 2.57436, 3.14, 5.0),
)
NIRYO_ACCEL_LIMITS = (1.5, 1.5, 1.4, 1.3, 1.8, 2.6)
NIRYO_TOOL_XYZ = (0, 0, 0.0073)
NIRYO_TOOL_RPY = (-math.pi / 2, -math.pi / 2, 0)

# Link geometry in each link frame (the frame of the joint that moves it) and its mass (kg).
NIRYO_LINKS = {
    "base_link": (0.9, (Primitive("cylinder", (0.065, 0.103), (0, 0, 0.0515)),)),
    "shoulder_link": (0.45, (Primitive("cylinder", (0.042, 0.080), (0, 0, 0.040)),)),
    "arm_link": (
        0.55,
        (
            Primitive("box", (0.210, 0.036, 0.045), (0.105, 0, 0)),
            Primitive("cylinder", (0.032, 0.070), (0, 0, 0)),
        ),
    ),
    "elbow_link": (0.25, (Primitive("box", (0.070, 0.065, 0.050), (0.020, 0.012, 0)),)),
    "forearm_link": (0.30, (Primitive("cylinder", (0.022, 0.160), (0, 0, 0.095)),)),
    "wrist_link": (0.12, (Primitive("box", (0.036, 0.034, 0.034), (0.008, -0.003, 0)),)),
    "hand_link": (0.04, (Primitive("cylinder", (0.019, 0.008), (0, 0, 0.004)),)),
}
# Links near the objects get collision geometry (point contact); the rest are visual only.
NIRYO_COLLIDING = ("forearm_link", "wrist_link", "hand_link")
ARM_RGBA = (0.80, 0.82, 0.85, 1.0)
ARM_ACCENT_RGBA = (0.10, 0.20, 0.45, 1.0)

# ---- Parallel-jaw gripper ----------------------------------------------------------------------
# Frame B (base) z is the approach axis; the fingers slide along +-y. q = distance of each pad's
# inner face from the centre line, so the opening is 2 q.
GRIPPER_PALM = Primitive("box", (0.040, 0.110, 0.060), (0, 0, 0.030))
GRIPPER_FINGER_Z0 = 0.060  # finger joint origin along B z
GRIPPER_FINGER_BLOCK = Primitive("box", (0.020, 0.010, 0.055), (0, 0.011, 0.0275))
GRIPPER_PAD = Primitive("box", (0.020, 0.006, 0.030), (0, 0.003, 0.040))
GRIPPER_TCP_Z = GRIPPER_FINGER_Z0 + 0.040  # centre of the pads
GRIPPER_MAX_Q = 0.045  # 9 cm opening
GRIPPER_FORCE_LIMIT = 15.0  # N per finger
GRIPPER_FINGER_MASS = 0.03
GRIPPER_PALM_MASS = 0.20
# Wrist camera (RealSense D435-like) on the palm, beside the fingers, looking along the approach.
# Drake's camera frame is OpenCV's: z forward, x right, y down. x_C = y_B, y_C = -x_B.
WRIST_CAMERA_XYZ = (-0.050, 0.0, 0.020)
WRIST_CAMERA_RPY = (0.0, 0.0, math.pi / 2)
PAD_MODULUS = 1.0e6
PAD_MU = 1.0
PAD_DISSIPATION = 5.0

# ---- Table, workspace, marker ------------------------------------------------------------------
TABLE_SIZE = (0.90, 1.00, 0.04)
TABLE_CENTER = (0.15, 0.0)
TABLE_MU = 0.5
WORKSPACE_SIZE = 0.15  # definition 2.1: a 15x15 cm square
MARKER_SIZE = 0.07  # the public Niryo code uses a 7 cm ArUco marker
MARKER_MARGIN = 0.010  # white border around the black marker square
MARKER_DICT = "DICT_4X4_50"
MARKER_IDS = (0, 1, 2, 3)  # a ring of plates around the workspace (core.scenario): every GDP sees two
MARKER_THICKNESS = 0.003
MARKER_TEXTURE_PX = 600  # pixels across the black square

OBJECT_MODULUS = 1.0e6
PAD_RESOLUTION = 0.005
OBJECT_DISSIPATION = 5.0


# ---- small XML helpers -----------------------------------------------------------------------
def _f(v: float) -> str:
    s = f"{v:.6g}"
    return "0" if s == "-0" else s


def _pose(xyz: Sequence[float], rpy: Sequence[float], relative_to: str | None = None) -> str:
    rel = f' relative_to="{relative_to}"' if relative_to else ""
    return f"<pose{rel}>{' '.join(_f(v) for v in (*xyz, *rpy))}</pose>"


def _shape(p: Primitive) -> str:
    if p.kind == "box":
        return f"<box><size>{' '.join(_f(s) for s in p.size)}</size></box>"
    if p.kind == "cylinder":
        return f"<cylinder><radius>{_f(p.size[0])}</radius><length>{_f(p.size[1])}</length></cylinder>"
    if p.kind == "sphere":
        return f"<sphere><radius>{_f(p.size[0])}</radius></sphere>"
    if p.kind == "capsule":
        return f"<capsule><radius>{_f(p.size[0])}</radius><length>{_f(p.size[1])}</length></capsule>"
    if p.kind == "ellipsoid":
        return f"<ellipsoid><radii>{' '.join(_f(s) for s in p.size)}</radii></ellipsoid>"
    raise ValueError(p.kind)


def _material(rgba: Sequence[float]) -> str:
    c = " ".join(_f(v) for v in rgba)
    return f"<material><diffuse>{c}</diffuse><ambient>{c}</ambient></material>"


def _visual(name: str, p: Primitive, rgba: Sequence[float]) -> str:
    return (
        f'<visual name="{name}">{_pose(p.xyz, p.rpy)}<geometry>{_shape(p)}</geometry>{_material(rgba)}</visual>'
    )


def _proximity(
    mu: float,
    compliant: bool | None = None,
    modulus: float = 1e6,
    resolution: float | None = None,
    dissipation: float | None = None,
) -> str:
    """Proximity properties: compliant=True/False for hydroelastic compliant/rigid, None = point."""
    items = []
    if compliant is True:
        items.append("<drake:compliant_hydroelastic/>")
        items.append(f"<drake:hydroelastic_modulus>{_f(modulus)}</drake:hydroelastic_modulus>")
    elif compliant is False:
        items.append("<drake:rigid_hydroelastic/>")
    if resolution is not None:
        items.append(f"<drake:mesh_resolution_hint>{_f(resolution)}</drake:mesh_resolution_hint>")
    if dissipation is not None:
        items.append(f"<drake:hunt_crossley_dissipation>{_f(dissipation)}</drake:hunt_crossley_dissipation>")
    # Discrete plants use mu_dynamic only; set both so point contact and hydroelastic agree.
    items.append(f"<drake:mu_dynamic>{_f(mu)}</drake:mu_dynamic>")
    items.append(f"<drake:mu_static>{_f(mu)}</drake:mu_static>")
    return "<drake:proximity_properties>" + "".join(items) + "</drake:proximity_properties>"


def _collision(name: str, p: Primitive, props: str) -> str:
    return f'<collision name="{name}">{_pose(p.xyz, p.rpy)}<geometry>{_shape(p)}</geometry>{props}</collision>'


def spatial_inertia(prims: Iterable[Primitive], mass: float):
    """Spatial inertia about the link origin of uniform-density primitives scaled to `mass`."""
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.tree import SpatialInertia

    prims = list(prims)
    density = mass / sum(p.volume() for p in prims)
    total = None
    for p in prims:
        z = np.array([0.0, 0.0, 1.0])
        if p.kind == "box":
            M = SpatialInertia.SolidBoxWithDensity(density, *p.size)
        elif p.kind == "cylinder":
            M = SpatialInertia.SolidCylinderWithDensity(density, p.size[0], p.size[1], z)
        elif p.kind == "sphere":
            M = SpatialInertia.SolidSphereWithDensity(density, p.size[0])
        elif p.kind == "capsule":
            M = SpatialInertia.SolidCapsuleWithDensity(density, p.size[0], p.size[1], z)
        elif p.kind == "ellipsoid":
            M = SpatialInertia.SolidEllipsoidWithDensity(density, *p.size)
        else:
            raise ValueError(p.kind)
        X = RigidTransform(RollPitchYaw(p.rpy), p.xyz)
        # About its own centre, expressed in the primitive frame -> link frame, shifted to origin.
        M = M.ReExpress(X.rotation()).Shift(-X.translation())
        if total is None:
            total = M
        else:
            total += M
    return total


def _inertial(prims: Iterable[Primitive], mass: float) -> str:
    M = spatial_inertia(prims, mass)
    com = M.get_com()
    Icm = M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
    I = Icm
    return (
        f"<inertial>{_pose(com, (0, 0, 0))}<mass>{_f(M.get_mass())}</mass><inertia>"
        f"<ixx>{I[0, 0]:.6e}</ixx><ixy>{I[0, 1]:.6e}</ixy><ixz>{I[0, 2]:.6e}</ixz>"
        f"<iyy>{I[1, 1]:.6e}</iyy><iyz>{I[1, 2]:.6e}</iyz><izz>{I[2, 2]:.6e}</izz></inertia></inertial>"
    )


def _sdf(model: str, body: str) -> str:
    return f'<?xml version="1.0"?>\n<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n<model name="{model}">\n{body}\n</model>\n</sdf>\n'


# ---- models -----------------------------------------------------------------------------------
def niryo_one_sdf() -> str:
    parts = []
    parents = {child: (parent, xyz, rpy) for _, parent, child, xyz, rpy, *_ in NIRYO_JOINTS}
    for i, (link, (mass, prims)) in enumerate(NIRYO_LINKS.items()):
        pose = ""
        if link in parents:
            parent, xyz, rpy = parents[link]
            pose = _pose(xyz, rpy, parent)
        rgba = ARM_ACCENT_RGBA if i % 2 else ARM_RGBA
        vis = "".join(_visual(f"visual_{k}", p, rgba) for k, p in enumerate(prims))
        col = ""
        if link in NIRYO_COLLIDING:
            col = "".join(_collision(f"collision_{k}", p, _proximity(0.5)) for k, p in enumerate(prims))
        parts.append(f'<link name="{link}">{pose}{_inertial(prims, mass)}{vis}{col}</link>')
    for name, parent, child, _, _, lo, hi, vel, effort in NIRYO_JOINTS:
        parts.append(
            f'<joint name="{name}" type="revolute"><parent>{parent}</parent><child>{child}</child>'
            f"<axis><xyz>0 0 1</xyz><limit><lower>{_f(lo)}</lower><upper>{_f(hi)}</upper>"
            f"<velocity>{_f(vel)}</velocity><effort>{_f(effort)}</effort></limit>"
            f"<dynamics><damping>0.05</damping></dynamics></axis></joint>"
        )
    parts.append(f'<frame name="tool_link" attached_to="hand_link">{_pose(NIRYO_TOOL_XYZ, NIRYO_TOOL_RPY, "hand_link")}</frame>')
    parts.append(
        '<joint name="base_weld" type="fixed"><parent>world</parent><child>base_link</child></joint>'
    )
    return _sdf("niryo_one", "\n".join(parts))


def gripper_sdf() -> str:
    pad_props = _proximity(PAD_MU, True, PAD_MODULUS, PAD_RESOLUTION, PAD_DISSIPATION)
    palm = (
        f'<link name="base">{_inertial([GRIPPER_PALM], GRIPPER_PALM_MASS)}'
        f'{_visual("palm", GRIPPER_PALM, (0.15, 0.15, 0.17, 1))}'
        f'{_visual("camera", Primitive("box", (0.025, 0.090, 0.025), (WRIST_CAMERA_XYZ[0], WRIST_CAMERA_XYZ[1], WRIST_CAMERA_XYZ[2] - 0.0135)), (0.2, 0.2, 0.22, 1))}'
        f'{_collision("palm", GRIPPER_PALM, _proximity(0.5))}</link>'
    )
    parts = [palm]
    for side, yaw in (("left", 0.0), ("right", math.pi)):
        prims = [GRIPPER_FINGER_BLOCK, GRIPPER_PAD]
        parts.append(
            f'<link name="{side}_finger">{_pose((0, 0, GRIPPER_FINGER_Z0), (0, 0, yaw), "base")}'
            f"{_inertial(prims, GRIPPER_FINGER_MASS)}"
            f'{_visual("finger", GRIPPER_FINGER_BLOCK, (0.25, 0.25, 0.28, 1))}'
            f'{_visual("pad", GRIPPER_PAD, (0.1, 0.1, 0.1, 1))}'
            f'{_collision("finger", GRIPPER_FINGER_BLOCK, _proximity(0.5))}'
            f'{_collision("pad", GRIPPER_PAD, pad_props)}</link>'
        )
        parts.append(
            f'<joint name="{side}_finger_slider" type="prismatic"><parent>base</parent><child>{side}_finger</child>'
            f"<axis><xyz>0 1 0</xyz><limit><lower>0</lower><upper>{_f(GRIPPER_MAX_Q)}</upper>"
            f"<velocity>0.15</velocity><effort>{_f(GRIPPER_FORCE_LIMIT)}</effort></limit>"
            f"<dynamics><damping>1.0</damping></dynamics></axis></joint>"
        )
    parts.append(f'<frame name="tcp" attached_to="base">{_pose((0, 0, GRIPPER_TCP_Z), (0, 0, 0), "base")}</frame>')
    parts.append(f'<frame name="wrist_camera" attached_to="base">{_pose(WRIST_CAMERA_XYZ, WRIST_CAMERA_RPY, "base")}</frame>')
    parts.append(
        '<drake:collision_filter_group name="gripper"><drake:member>base</drake:member>'
        "<drake:member>left_finger</drake:member><drake:member>right_finger</drake:member>"
        "<drake:ignored_collision_filter_group>gripper</drake:ignored_collision_filter_group>"
        "</drake:collision_filter_group>"
    )
    return _sdf("parallel_jaw_gripper", "\n".join(parts))


def table_sdf() -> str:
    top = Primitive("box", TABLE_SIZE, (TABLE_CENTER[0], TABLE_CENTER[1], -TABLE_SIZE[2] / 2))
    body = (
        f'<link name="table">{_inertial([top], 20.0)}{_visual("top", top, (0.72, 0.62, 0.48, 1))}'
        f'{_collision("top", top, _proximity(TABLE_MU, False))}</link>'
        '<joint name="table_weld" type="fixed"><parent>world</parent><child>table</child></joint>'
    )
    return _sdf("table", body)


def workspace_sdf() -> str:
    """The 15x15 cm workspace square as four thin visual strips; its frame is the square's centre."""
    h, w, t = WORKSPACE_SIZE / 2, 0.004, 0.0004
    strips = [
        Primitive("box", (WORKSPACE_SIZE + w, w, t), (0, h, t / 2)),
        Primitive("box", (WORKSPACE_SIZE + w, w, t), (0, -h, t / 2)),
        Primitive("box", (w, WORKSPACE_SIZE + w, t), (h, 0, t / 2)),
        Primitive("box", (w, WORKSPACE_SIZE + w, t), (-h, 0, t / 2)),
    ]
    vis = "".join(_visual(f"edge_{k}", p, (0.05, 0.05, 0.05, 1)) for k, p in enumerate(strips))
    return _sdf("workspace", f'<link name="square">{_inertial(strips, 0.01)}{vis}</link>')


def marker_plate_sdf(marker_id: int) -> str:
    side = MARKER_SIZE + 2 * MARKER_MARGIN
    box = Primitive("box", (side, side, MARKER_THICKNESS), (0, 0, -MARKER_THICKNESS / 2))
    body = (
        f'<link name="plate">{_inertial([box], 0.02)}'
        f'<visual name="marker"><geometry><mesh><uri>package://{PACKAGE}/marker/aruco_plate_{marker_id}.obj</uri>'
        f"</mesh></geometry></visual>"
        f'{_collision("plate", box, _proximity(TABLE_MU, False))}</link>'
    )
    return _sdf(f"aruco_plate_{marker_id}", body)


def object_sdf(model: obj.ObjectModel) -> str:
    if isinstance(model, obj.MeshObject):  # imported from a file (core.mesh_import): its own SDF
        return model.sdf_text()
    props = _proximity(model.mu, True, OBJECT_MODULUS, model.resolution, OBJECT_DISSIPATION)
    if model.mesh:
        vis = (
            f'<visual name="visual"><geometry><mesh><uri>package://{PACKAGE}/objects/{model.mesh}</uri>'
            f"</mesh></geometry>{_material(model.rgba)}</visual>"
        )
    else:
        vis = "".join(_visual(f"visual_{k}", p, model.rgba) for k, p in enumerate(model.primitives))
    col = "".join(_collision(f"collision_{k}", p, props) for k, p in enumerate(model.primitives))
    body = f'<link name="body">{_inertial(model.primitives, model.mass())}{vis}{col}</link>'
    return _sdf(model.name, body)


# ---- meshes -----------------------------------------------------------------------------------
class Mesh:
    """A triangle mesh with per-vertex normals and texture coordinates, written as OBJ."""

    def __init__(self):
        self.v: list[np.ndarray] = []
        self.n: list[np.ndarray] = []
        self.t: list[tuple[float, float]] = []
        self.f: list[tuple[int, int, int]] = []

    def add(self, v, n, t, faces):
        base = len(self.v)
        self.v += [np.asarray(x, float) for x in v]
        self.n += [np.asarray(x, float) / max(np.linalg.norm(x), 1e-12) for x in n]
        self.t += [tuple(x) for x in t]
        self.f += [(a + base, b + base, c + base) for a, b, c in faces]

    def obj(self, header: str, mtl: str | None = None, material: str | None = None) -> str:
        out = [f"# {header}"]
        if mtl:
            out += [f"mtllib {mtl}", f"usemtl {material}"]
        out += [f"v {_f(x)} {_f(y)} {_f(z)}" for x, y, z in self.v]
        out += [f"vt {_f(u)} {_f(w)}" for u, w in self.t]
        out += [f"vn {_f(x)} {_f(y)} {_f(z)}" for x, y, z in self.n]
        out += [f"f {a + 1}/{a + 1}/{a + 1} {b + 1}/{b + 1}/{b + 1} {c + 1}/{c + 1}/{c + 1}" for a, b, c in self.f]
        return "\n".join(out) + "\n"


def _box_mesh(mesh: Mesh, size, X=np.eye(4), uv_of=None):
    h = np.asarray(size, float) / 2
    for axis in range(3):
        for sign in (-1, 1):
            nrm = np.zeros(3)
            nrm[axis] = sign
            u_ax, v_ax = [a for a in range(3) if a != axis]
            corners, uvs = [], []
            for cu, cv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis] = sign * h[axis]
                p[u_ax] = cu * h[u_ax]
                p[v_ax] = cv * h[v_ax]
                corners.append(p)
                uvs.append(uv_of(p, nrm) if uv_of else ((cu + 1) / 2, (cv + 1) / 2))
            faces = []
            for a, b, c in ((0, 1, 2), (0, 2, 3)):
                outward = np.cross(corners[b] - corners[a], corners[c] - corners[a]) @ nrm > 0
                faces.append((a, b, c) if outward else (a, c, b))
            _add_transformed(mesh, corners, [nrm] * 4, uvs, faces, X)


def _add_transformed(mesh, v, n, t, faces, X):
    R, p = X[:3, :3], X[:3, 3]
    mesh.add([R @ x + p for x in v], [R @ x for x in n], t, faces)


def _cylinder_mesh(mesh: Mesh, r, length, X, segments=32):
    v, n, t, f = [], [], [], []
    for i in range(segments + 1):
        a = 2 * math.pi * i / segments
        c, s = math.cos(a), math.sin(a)
        for z in (-length / 2, length / 2):
            v.append((r * c, r * s, z))
            n.append((c, s, 0))
            t.append((i / segments, 0.0 if z < 0 else 1.0))
    for i in range(segments):
        a, b, c2, d = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
        f += [(a, c2, d), (a, d, b)]
    for z, sgn in ((-length / 2, -1), (length / 2, 1)):
        k0 = len(v)
        v.append((0, 0, z))
        n.append((0, 0, sgn))
        t.append((0.5, 0.5))
        for i in range(segments + 1):
            a = 2 * math.pi * i / segments
            v.append((r * math.cos(a), r * math.sin(a), z))
            n.append((0, 0, sgn))
            t.append((0.5 + 0.5 * math.cos(a), 0.5 + 0.5 * math.sin(a)))
        for i in range(segments):
            tri = (k0, k0 + 1 + i, k0 + 2 + i)
            f.append(tri if sgn > 0 else (tri[0], tri[2], tri[1]))
    _add_transformed(mesh, v, n, t, f, X)


def _X(p: Primitive) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = obj._rpy_matrix(p.rpy)
    X[:3, 3] = p.xyz
    return X


def banana_mesh(stations: int = 48, ring: int = 24) -> Mesh:
    """A tapered tube swept along the banana's centre line (smooth normals, full vt coverage)."""
    mesh = Mesh()
    s = np.linspace(-1.0, 1.0, stations)
    c = obj.banana_centerline(s)
    r = obj.banana_radius(s)
    v, n, t, f = [], [], [], []
    for i, si in enumerate(s):
        a = si * obj.BANANA_HALF_ANGLE
        tangent = np.array([-math.sin(a), math.cos(a), 0.0])
        radial = np.array([math.cos(a), math.sin(a), 0.0])
        up = np.cross(radial, tangent)
        for j in range(ring + 1):
            b = 2 * math.pi * j / ring
            d = math.cos(b) * radial + math.sin(b) * up
            v.append(c[i] + r[i] * d)
            n.append(d)
            t.append((i / (stations - 1), j / ring))
    w = ring + 1
    for i in range(stations - 1):
        for j in range(ring):
            a, b, c2, d = i * w + j, i * w + j + 1, (i + 1) * w + j, (i + 1) * w + j + 1
            f += [(a, c2, d), (a, d, b)]
    mesh.add(v, n, t, f)
    return mesh


def drill_mesh() -> Mesh:
    mesh = Mesh()
    for p in obj.CATALOGUE["drill"].primitives:
        if p.kind == "box":
            _box_mesh(mesh, p.size, _X(p))
        else:
            _cylinder_mesh(mesh, p.size[0], p.size[1], _X(p))
    return mesh


def marker_plate_mesh() -> Mesh:
    """The plate's top face carries the marker texture; other faces sample the white border.

    The plate frame is OpenCV's ArUco marker frame: origin at the marker centre, x to the marker's
    right, y to its top, z out of the face.
    """
    side = MARKER_SIZE + 2 * MARKER_MARGIN
    X = np.eye(4)
    X[2, 3] = -MARKER_THICKNESS / 2
    mesh = Mesh()

    def uv(p, nrm):
        if nrm[2] > 0.5:
            return (p[0] / side + 0.5, p[1] / side + 0.5)
        return (0.02, 0.02)

    _box_mesh(mesh, (side, side, MARKER_THICKNESS), X, uv)
    return mesh


def marker_texture(marker_id: int) -> np.ndarray:
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, MARKER_DICT))
    img = cv2.aruco.generateImageMarker(dictionary, marker_id, MARKER_TEXTURE_PX)
    margin = int(round(MARKER_TEXTURE_PX * MARKER_MARGIN / MARKER_SIZE))
    img = cv2.copyMakeBorder(img, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=255)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)


PACKAGE_XML = f"""<?xml version="1.0"?>
<package format="2">
  <name>{PACKAGE}</name>
  <version>0.1.0</version>
  <description>Models of drake_grasp: Niryo One arm, parallel-jaw gripper, table, ArUco plate, YCB-like objects.</description>
  <maintainer email="drake_grasp@example.org">drake_grasp</maintainer>
  <license>BSD-3-Clause</license>
</package>
"""


def generated_files() -> dict[str, str | bytes]:
    """Every file of sdf/ by relative path, as text (or PNG bytes)."""
    import cv2

    files: dict[str, str | bytes] = {
        "package.xml": PACKAGE_XML,
        "niryo_one.sdf": niryo_one_sdf(),
        "parallel_jaw_gripper.sdf": gripper_sdf(),
        "table.sdf": table_sdf(),
        "workspace.sdf": workspace_sdf(),
        "objects/banana.obj": banana_mesh().obj("banana, generated by drake_grasp.core.assets"),
        "objects/drill.obj": drill_mesh().obj("drill, generated by drake_grasp.core.assets"),
    }
    for k in MARKER_IDS:
        files[f"marker/aruco_plate_{k}.sdf"] = marker_plate_sdf(k)
        files[f"marker/aruco_plate_{k}.obj"] = marker_plate_mesh().obj(
            f"ArUco plate {k}", f"aruco_plate_{k}.mtl", "marker"
        )
        files[f"marker/aruco_plate_{k}.mtl"] = f"newmtl marker\nKa 1 1 1\nKd 1 1 1\nmap_Kd aruco_plate_{k}.png\n"
        ok, png = cv2.imencode(".png", marker_texture(k))
        assert ok
        files[f"marker/aruco_plate_{k}.png"] = png.tobytes()
    for name, model in obj.CATALOGUE.items():
        files[f"objects/{name}.sdf"] = object_sdf(model)
    return files


def write_all(root: Path = SDF_DIR) -> list[Path]:
    written = []
    for rel, content in generated_files().items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
        written.append(path)
    return written


def stale_files(root: Path = SDF_DIR) -> list[str]:
    """Relative paths whose committed content differs from what this module generates."""
    stale = []
    for rel, content in generated_files().items():
        path = root / rel
        if not path.exists():
            stale.append(rel)
            continue
        have = path.read_bytes() if isinstance(content, bytes) else path.read_text()
        if have != content:
            stale.append(rel)
    return stale


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only report files that are out of date")
    args = ap.parse_args(argv)
    if args.check:
        stale = stale_files()
        for rel in stale:
            print(f"out of date: sdf/{rel}")
        return 1 if stale else 0
    for p in write_all():
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
