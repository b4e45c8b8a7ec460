"""Objects from files: a triangle mesh (OBJ, STL, PLY) or a single-body SDF/URDF model, made into
what a catalogue object has.

    load        the mesh (an SDF/URDF: its one link's collision geometry), times --scale
    check       not empty; watertight, or made so by safe repairs (merge duplicate vertices, drop
                degenerate and duplicate faces, fill small holes, make the winding consistent);
                positive volume; a plausible size (a mesh in millimetres read as metres is caught)
    mass        --mass, else the file's <mass>, else volume x density (default: PLA at 50 % infill);
                inertia of the solid about its centre of mass, which becomes the object frame O
    collision   convex pieces: the convex hull when the mesh is (nearly) convex, else CoACD's
                approximate convex decomposition; each piece a <drake:declare_convex/> mesh with
                compliant hydroelastic properties like the catalogue's (modulus 1e6 Pa, Hunt-Crossley
                5 s/m, mu_dynamic), so point contact and hydroelastic contact both have a model
    rest poses  trimesh's stable poses of the convex hull (most probable first; poses that look the
                same from above are kept once), each dropped on a table in the physics for 1 s: a
                pose is kept when it turns by less than 8 degrees
    grasps      the antipodal ground truth from the complete surface mesh (core.antipodal); the
                grasp sites kept for the scripted pick are those executable straight down in a rest
                pose; no such grasp in any rest pose = the object does not fit the 9 cm gripper

Every problem is an ObjectImportError naming the file and what to do. `import_object` writes the
object's folder (core.objects.load_mesh_object reads it): model.sdf, visual.obj, piece_K.obj,
arrays.npz, meta.json.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import time
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from drake_grasp.core import antipodal, assets
from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.objects import PLA_DENSITY, PLA_INFILL, PLA_MU, MeshObject, load_mesh_object

IMPORT_VERSION = 1  # bump when the import's results change: every cached import is redone
MESH_SUFFIXES = (".obj", ".stl", ".ply")
MODEL_SUFFIXES = (".sdf", ".urdf")
MAX_SIZE_M = 0.5  # larger than this across is not an object for a 9 cm gripper: wrong units
MIN_SIZE_M = 0.005
CONVEX_RATIO = 1.03  # hull volume / mesh volume below this: the hull is the collision model
MAX_PIECES = 16
HULL_GRID = 0.00025
SETTLE_S = 1.0
SETTLE_MAX_DEG = 8.0
MAX_REST_POSES = 3
DEFAULT_RGBA = (0.55, 0.45, 0.85, 1.0)


class ObjectImportError(DrakeGraspError, ValueError):
    """A file that cannot be made into an object (the message names the file and the problem)."""


@dataclass(frozen=True)
class ImportOptions:
    """How to read a file: scale (file units -> metres), mass (kg) or density (kg/m^3; mass wins),
    friction (mu_dynamic of the object's surface) and colour; None = the file's or the default."""

    scale: float = 1.0
    mass: Optional[float] = None
    density: Optional[float] = None
    mu: Optional[float] = None
    rgba: Optional[tuple] = None

    def validate(self, source: str) -> None:
        for k in ("scale", "mass", "density", "mu"):
            v = getattr(self, k)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ObjectImportError(f"{source}: {k} must be a positive number, not {v}")
        if self.rgba is not None and (len(self.rgba) not in (3, 4) or not all(0 <= c <= 1 for c in self.rgba)):
            raise ObjectImportError(f"{source}: rgba needs 3 or 4 numbers in 0..1, not {self.rgba}")


def content_hash(path, options: ImportOptions = ImportOptions()) -> str:
    """SHA-256 of the file's bytes (and of the meshes an SDF/URDF names), the options and the
    importer's version: a changed file, or other options, is another import."""
    path = Path(path)
    h = hashlib.sha256()
    h.update(f"v{IMPORT_VERSION}:{json.dumps(asdict(options), sort_keys=True)}".encode())
    h.update(_read_bytes(path))
    if path.suffix.lower() in MODEL_SUFFIXES:
        for ref in _model_mesh_files(path):
            if ref.is_file():
                h.update(ref.read_bytes())
    return h.hexdigest()


def _read_bytes(path: Path) -> bytes:
    if not path.exists():
        raise ObjectImportError(f"{path}: no such file")
    if path.is_dir():
        raise ObjectImportError(f"{path}: is a folder, not a mesh or model file")
    try:
        return path.read_bytes()
    except OSError as e:
        raise ObjectImportError(f"{path}: cannot read ({e.strerror})") from None


# ---- reading files -------------------------------------------------------------------------------
def _trimesh():
    import trimesh

    return trimesh


def _load_mesh_file(path: Path, scale=(1.0, 1.0, 1.0)):
    trimesh = _trimesh()
    _read_bytes(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ObjectImportError(f"{path}: not a mesh file this importer reads ({', '.join(MESH_SUFFIXES)})")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds on a bad file
        raise ObjectImportError(f"{path}: unreadable mesh ({type(e).__name__}: {' '.join(str(e).split())[:120]})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise ObjectImportError(f"{path}: the mesh is empty (no triangles)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ObjectImportError(f"{path}: the mesh has vertices that are not finite numbers")
    if np.any(np.asarray(scale, dtype=float) != 1.0):
        S = np.eye(4)
        S[:3, :3] = np.diag(np.broadcast_to(np.asarray(scale, dtype=float), 3))
        mesh.apply_transform(S)
    return mesh


def _floats(text, n, source, what):
    vals = [float(v) for v in (text or "").split()]
    if len(vals) != n:
        raise ObjectImportError(f"{source}: {what} needs {n} numbers, got {text!r}")
    return vals


def _rpy_xyz_matrix(xyz, rpy) -> np.ndarray:
    from drake_grasp.core.objects import _rpy_matrix

    X = np.eye(4)
    X[:3, :3] = _rpy_matrix(rpy)
    X[:3, 3] = xyz
    return X


def _resolve_uri(uri: str, base: Path, source: str) -> Path:
    uri = uri.strip()
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    if "://" in uri:
        raise ObjectImportError(f"{source}: mesh URI {uri!r}: only relative paths and file:// URIs are resolved "
                                "here (copy the mesh beside the model file)")
    p = Path(uri)
    return p if p.is_absolute() else base / p


def _links(root, kind):
    if kind == ".sdf":
        models = root.findall("model") if root.tag == "sdf" else [root]
        if len(models) != 1:
            return None, len(models)
        return models[0].findall("link"), 1
    return root.findall("link"), 1


def _model_tree(path: Path):
    try:
        return ET.fromstring(_read_bytes(path))
    except ET.ParseError as e:
        raise ObjectImportError(f"{path}: not valid XML ({e})") from None


def _model_mesh_files(path: Path) -> list[Path]:
    try:
        root = ET.fromstring(path.read_bytes())
    except (ET.ParseError, OSError):
        return []
    out = []
    for el in root.iter():
        if el.tag == "uri" and el.text:
            out.append(_resolve_uri(el.text, path.parent, str(path)) if "://" not in el.text or el.text.startswith("file://") else Path("/nonexistent"))
        if el.tag == "mesh" and el.get("filename"):
            f = el.get("filename")
            out.append(_resolve_uri(f, path.parent, str(path)) if "://" not in f or f.startswith("file://") else Path("/nonexistent"))
    return out


def _load_model_file(path: Path):
    """(mesh in the link frame, {mass, mu}) of a single-link SDF or URDF's collision geometry."""
    trimesh = _trimesh()
    root = _model_tree(path)
    kind = path.suffix.lower()
    links, n_models = _links(root, kind)
    if links is None:
        raise ObjectImportError(f"{path}: has {n_models} models; one model with one link is needed")
    if len(links) != 1:
        raise ObjectImportError(f"{path}: has {len(links)} links; an object must be a single rigid body "
                                "(one link): merge its parts or import its mesh")
    link = links[0]
    parts = []
    for col in link.findall("collision"):
        geo = col.find("geometry")
        if geo is None:
            continue
        if kind == ".sdf":
            pose = col.find("pose")
            vals = _floats(pose.text, 6, path, "collision <pose>") if pose is not None else [0.0] * 6
        else:
            origin = col.find("origin")
            vals = ([*_floats(origin.get("xyz", "0 0 0"), 3, path, "origin xyz"),
                     *_floats(origin.get("rpy", "0 0 0"), 3, path, "origin rpy")] if origin is not None else [0.0] * 6)
        X = _rpy_xyz_matrix(vals[:3], vals[3:])
        m = None
        if (box := geo.find("box")) is not None:
            size = _floats(box.findtext("size") if kind == ".sdf" else box.get("size"), 3, path, "box size")
            m = trimesh.creation.box(extents=size)
        elif (cyl := geo.find("cylinder")) is not None:
            r = float(cyl.findtext("radius") if kind == ".sdf" else cyl.get("radius"))
            length = float(cyl.findtext("length") if kind == ".sdf" else cyl.get("length"))
            m = trimesh.creation.cylinder(radius=r, height=length, sections=48)
        elif (sph := geo.find("sphere")) is not None:
            r = float(sph.findtext("radius") if kind == ".sdf" else sph.get("radius"))
            m = trimesh.creation.icosphere(subdivisions=3, radius=r)
        elif (mesh_el := geo.find("mesh")) is not None:
            uri = mesh_el.findtext("uri") if kind == ".sdf" else mesh_el.get("filename")
            if not uri:
                raise ObjectImportError(f"{path}: a collision <mesh> names no file")
            scale_text = mesh_el.findtext("scale") if kind == ".sdf" else mesh_el.get("scale")
            scale = _floats(scale_text, 3, path, "mesh scale") if scale_text else [1.0, 1.0, 1.0]
            m = _load_mesh_file(_resolve_uri(uri, path.parent, str(path)), scale)
        if m is not None:
            m.apply_transform(X)
            parts.append(m)
    if not parts:
        raise ObjectImportError(f"{path}: its link has no collision geometry (box, cylinder, sphere or mesh); "
                                "the physics needs one")
    info = {}
    if kind == ".sdf":
        mass = link.findtext("inertial/mass")
        mu = link.findtext(".//{http://drake.mit.edu}mu_dynamic")
    else:
        el = link.find("inertial/mass")
        mass = el.get("value") if el is not None else None
        mu = None
    if mass:
        info["mass"] = float(mass)
    if mu:
        info["mu"] = float(mu)
    mesh = parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)
    return mesh, info


def _load_source(path: Path):
    suffix = path.suffix.lower()
    if suffix in MODEL_SUFFIXES:
        _read_bytes(path)
        return _load_model_file(path)
    if suffix in MESH_SUFFIXES:
        return _load_mesh_file(path), {}
    _read_bytes(path)
    raise ObjectImportError(f"{path}: unknown file type {suffix or '(none)'}; give a mesh "
                            f"({', '.join(MESH_SUFFIXES)}) or a model ({', '.join(MODEL_SUFFIXES)})")


# ---- checks and repair -----------------------------------------------------------------------
def _repair(mesh, source: str) -> tuple[object, list[str]]:
    """The mesh made watertight by safe repairs, and the repairs it needed (ObjectImportError if it
    cannot be: holes larger than a triangle fan can close, edges shared by 3+ faces)."""
    trimesh = _trimesh()
    done = []
    if mesh.is_watertight and mesh.is_winding_consistent:
        return mesh, done
    mesh = mesh.copy()
    n0 = len(mesh.vertices)
    mesh.merge_vertices()
    if len(mesh.vertices) != n0:
        done.append(f"merged {n0 - len(mesh.vertices)} duplicate vertices")
    f0 = len(mesh.faces)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) != f0:
        done.append(f"dropped {f0 - len(mesh.faces)} degenerate or duplicate faces")
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
        if mesh.is_watertight:
            done.append("filled holes")
    if not mesh.is_watertight:
        open_edges = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
        raise ObjectImportError(f"{source}: the mesh is not watertight ({open_edges} open edges) and the safe "
                                "repairs (merge vertices, fill small holes) do not close it; close it in a mesh editor")
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        done.append("made the winding consistent")
    return mesh, done


def _convex_pieces(mesh, source: str) -> tuple[list, str]:
    trimesh = _trimesh()
    hull = mesh.convex_hull
    if hull.volume / mesh.volume < CONVEX_RATIO:
        return [hull], "convex hull"
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), threshold=0.05,
                            max_convex_hull=MAX_PIECES, preprocess_mode="auto", resolution=40, mcts_iterations=60,
                            mcts_max_depth=2, seed=0)
    # vertices on a 0.25 mm grid: Drake builds each compliant piece's pressure field from its hull,
    # and the hair-thin triangles CoACD leaves make degenerate elements there
    pieces = [trimesh.Trimesh(np.round(np.asarray(v) / HULL_GRID) * HULL_GRID, f).convex_hull
              for v, f in parts if len(f) >= 4]
    # slivers (under 0.01 cm^3 or 1 mm thin) add nothing to the contact and break Drake's hull
    pieces = [p for p in pieces if p.volume > 1e-8 and np.ptp(_footprint_axes(np.asarray(p.vertices)), axis=0).min() > 0.001]
    if not pieces:
        raise ObjectImportError(f"{source}: the convex decomposition returned no piece")
    return pieces, f"CoACD, {len(pieces)} convex pieces"


# ---- writing -----------------------------------------------------------------------------------
def _obj_text(V, F, header: str, normals=None) -> str:
    out = [f"# {header}"]
    out += [f"v {x:.6g} {y:.6g} {z:.6g}" for x, y, z in V]
    if normals is not None:
        out += [f"vn {x:.5g} {y:.5g} {z:.5g}" for x, y, z in normals]
        out += [f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}" for a, b, c in F]
    else:
        out += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    return "\n".join(out) + "\n"


def _sdf_text(name, mass, inertia, rgba, mu, n_pieces) -> str:
    props = assets._proximity(mu, True, assets.OBJECT_MODULUS, 0.005, assets.OBJECT_DISSIPATION)
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    inertial = (f"<inertial><pose>0 0 0 0 0 0</pose><mass>{mass:.6g}</mass><inertia><ixx>{ixx:.6e}</ixx>"
                f"<ixy>{ixy:.6e}</ixy><ixz>{ixz:.6e}</ixz><iyy>{iyy:.6e}</iyy><iyz>{iyz:.6e}</iyz>"
                f"<izz>{izz:.6e}</izz></inertia></inertial>")
    vis = (f'<visual name="visual"><geometry><mesh><uri>visual.obj</uri></mesh></geometry>'
           f"{assets._material(rgba)}</visual>")
    col = "".join(f'<collision name="collision_{k}"><geometry><mesh><uri>piece_{k}.obj</uri>'
                  f"<drake:declare_convex/></mesh></geometry>{props}</collision>" for k in range(n_pieces))
    return assets._sdf(name, f'<link name="body">{inertial}{vis}{col}</link>')


def _planes(pieces) -> tuple[np.ndarray, np.ndarray]:
    planes, idx = [], []
    for k, p in enumerate(pieces):
        n = np.asarray(p.face_normals)
        d = np.einsum("ij,ij->i", n, np.asarray(p.triangles)[:, 0])
        planes.append(np.column_stack([n, d]))
        idx.append(np.full(len(n), k))
    return np.vstack(planes), np.concatenate(idx)


# ---- rest poses ----------------------------------------------------------------------------------
def _rest_candidates(mesh) -> list[tuple[np.ndarray, float]]:
    """(R (3x3) of O on the table, probability) of the distinct stable poses, most probable first."""
    trimesh = _trimesh()
    transforms, probs = trimesh.poses.compute_stable_poses(mesh, center_mass=np.zeros(3), n_samples=1, sigma=0.0)
    out, seen = [], []
    hull = np.asarray(mesh.convex_hull.vertices)
    for T, p in zip(transforms, probs):
        R = np.asarray(T)[:3, :3]
        pts = hull @ R.T
        # what the camera sees from above: the height of O and the footprint's extents; poses that
        # look alike (the facets round a cylinder) are one pose, their probabilities summed
        ext = np.sort(np.ptp(_footprint_axes(pts[:, :2]), axis=0))
        sig = np.array([-pts[:, 2].min(), pts[:, 2].max() - pts[:, 2].min(), *ext])
        same = [k for k, s in enumerate(seen) if np.all(np.abs(sig - s) < 0.003)]
        if same:
            out[same[0]][1] += float(p)
            continue
        seen.append(sig)
        out.append([R, float(p)])
    out = [(R, p) for R, p in out if p >= 0.02]
    return sorted(out, key=lambda rp: -rp[1])


def _footprint_axes(xy: np.ndarray) -> np.ndarray:
    c = xy - xy.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    return c @ vt.T


def settle_alone(sdf_text: str, poses, settle_s: float = SETTLE_S, time_step: float = 0.005) -> list[tuple]:
    """Drops the one-body model of sdf_text (its link "body") alone on a rigid table from each 4x4
    pose in turn, for settle_s of physics: [(turn_deg, slide_m)] between the pose and where it
    settled. The import's rest-pose check; benchmarks/procedural_rest.py asks it of the shapes."""
    from pydrake.geometry import AddContactMaterial, AddRigidHydroelasticProperties, Box, ProximityProperties
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    out = []
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="lagged",
                                                      contact_model="hydroelastic_with_fallback"), builder)
    props = ProximityProperties()
    AddRigidHydroelasticProperties(props)
    AddContactMaterial(friction=CoulombFriction(assets.TABLE_MU, assets.TABLE_MU), properties=props)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.0, 0.0, -0.05]), Box(1.0, 1.0, 0.1), "table",
                                    props)
    Parser(plant).AddModelsFromString(sdf_text, "sdf")
    plant.Finalize()
    body = plant.GetBodyByName("body")
    diagram = builder.Build()
    for X in poses:
        ctx = diagram.CreateDefaultContext()
        pc = plant.GetMyMutableContextFromRoot(ctx)
        X0 = RigidTransform(np.asarray(X, float))
        plant.SetFreeBodyPose(pc, body, X0)
        Simulator(diagram, ctx).AdvanceTo(settle_s)
        X1 = plant.EvalBodyPoseInWorld(pc, body)
        turn = math.degrees(X0.rotation().InvertAndCompose(X1.rotation()).ToAngleAxis().angle())
        out.append((turn, float(np.linalg.norm((X1.translation() - X0.translation())[:2]))))
    return out


def _settle(model: MeshObject, rotations: list[np.ndarray]) -> list[dict]:
    """Drops the object in each orientation on a rigid table for SETTLE_S: turn (deg) and slide (m)."""
    poses = []
    for R in rotations:
        X = np.eye(4)
        X[:3, :3] = R
        X[2, 3] = -float((model.hull_points @ R.T)[:, 2].min()) + 0.0005
        poses.append(X)
    return [{"turn_deg": round(turn, 2), "slide_m": round(slide, 4)} for turn, slide in settle_alone(model.sdf_text(), poses)]


# ---- the import ------------------------------------------------------------------------------------
def _down(_centers):
    return np.tile([0.0, 0.0, -1.0], (len(_centers), 1))


def _rest_X(model: MeshObject, rpy) -> np.ndarray:
    from drake_grasp.core.objects import _rpy_matrix

    R = _rpy_matrix(rpy)
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = [0.0, 0.0, -float((model.hull_points @ R.T)[:, 2].min())]
    return X


def sanitize_name(text: str) -> str:
    s = re.sub(r"[^a-z0-9_]+", "_", text.lower()).strip("_")
    return s if s and s[0].isalpha() else f"obj_{s}"


def import_object(path, out_dir, name: str = "", options: ImportOptions = ImportOptions(), settle: bool = True,
                  log=None) -> dict:
    """Imports `path` into the folder `out_dir` (created; must not exist) and returns its meta dict."""
    t0 = time.perf_counter()
    path = Path(path)
    source = str(path)
    options.validate(source)
    sha = content_hash(path, options)
    mesh, info = _load_source(path)
    if options.scale != 1.0:
        mesh.apply_scale(float(options.scale))
    mesh, repairs = _repair(mesh, source)
    size = np.ptp(np.asarray(mesh.vertices), axis=0)
    if size.max() > MAX_SIZE_M:
        hint = " (a mesh in millimetres? pass --scale 0.001)" if size.max() > 5.0 else " (pass --scale to resize it)"
        raise ObjectImportError(f"{source}: size implausible for a grasped object: {size.max():.3g} m across{hint}")
    if size.max() < MIN_SIZE_M:
        raise ObjectImportError(f"{source}: size implausible: {size.max() * 1000:.2g} mm across (pass --scale)")
    if not (abs(mesh.volume) > 1e-9):
        raise ObjectImportError(f"{source}: the mesh encloses no volume ({mesh.volume:.3g} m^3): a flat or "
                                "open surface is not a solid")
    if mesh.volume < 0:  # inside out: turned the right way
        if mesh.volume < -1e-9:
            mesh.invert()
        else:
            raise ObjectImportError(f"{source}: the mesh encloses no volume ({mesh.volume:.3g} m^3): a flat or "
                                    "open surface is not a solid")
    volume = float(mesh.volume)
    density = options.density or PLA_DENSITY * PLA_INFILL
    mass = float(options.mass or (info.get("mass") if options.density is None else None) or volume * density)
    density = mass / volume
    com = np.asarray(mesh.center_mass, dtype=float)
    mesh.apply_translation(-com)  # O at the centre of mass
    mesh.density = density
    I = np.asarray(mesh.moment_inertia, dtype=float)
    inertia = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
    mu = float(options.mu or info.get("mu") or PLA_MU)
    rgba = tuple(float(c) for c in (options.rgba or DEFAULT_RGBA))
    rgba = rgba if len(rgba) == 4 else (*rgba, 1.0)
    name = sanitize_name(name or path.stem)
    if log:
        log(f"{source}: {len(mesh.faces)} faces, {size[0] * 100:.1f} x {size[1] * 100:.1f} x {size[2] * 100:.1f} cm, "
            f"{volume * 1e6:.1f} cm^3, {mass * 1000:.0f} g")
    t_decomp = time.perf_counter()
    pieces, collision = _convex_pieces(mesh, source)
    t_decomp = time.perf_counter() - t_decomp

    out = Path(out_dir)
    out.mkdir(parents=True)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    (out / "visual.obj").write_text(_obj_text(V, F, f"{name}: visual mesh", np.asarray(mesh.vertex_normals)))
    for k, p in enumerate(pieces):
        (out / f"piece_{k}.obj").write_text(_obj_text(np.asarray(p.vertices), np.asarray(p.faces), f"{name}: convex piece {k}"))
    (out / "model.sdf").write_text(_sdf_text(name, mass, inertia, rgba, mu, len(pieces)))
    planes, plane_piece = _planes(pieces)
    hull_pts = np.asarray(mesh.convex_hull.vertices)
    if len(hull_pts) > 600:
        hull_pts = hull_pts[np.random.default_rng(0).choice(len(hull_pts), 600, replace=False)]
    np.savez(out / "arrays.npz", vertices=V, faces=F, hull_points=hull_pts, planes=planes, plane_piece=plane_piece,
             **{f"piece_{k}": np.asarray(p.vertices) for k, p in enumerate(pieces)})
    meta = {"name": name, "source": str(path.resolve()), "sha256": sha, "import_version": IMPORT_VERSION,
            "options": asdict(options), "mass_kg": mass, "volume_m3": volume, "density": density,
            "com_O": [0.0, 0.0, 0.0], "com_in_file": com.tolist(), "inertia": list(inertia),
            "size": size.tolist(), "mu": mu, "rgba": list(rgba), "resolution": 0.005,
            "faces": len(F), "repairs": repairs, "collision": collision, "pieces": len(pieces),
            "rest_poses": [{"name": "as_given", "rpy": [0.0, 0.0, 0.0]}], "grasp_sites": []}
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    model = load_mesh_object(out)

    from pydrake.math import RollPitchYaw, RotationMatrix

    t_rest = time.perf_counter()
    cands = _rest_candidates(mesh)[: MAX_REST_POSES * 2]
    settled = _settle(model, [R for R, _ in cands]) if settle else [{"turn_deg": 0.0, "slide_m": 0.0}] * len(cands)
    t_rest = time.perf_counter() - t_rest
    t_gt = time.perf_counter()
    gt = antipodal.sample_antipodal(model, n_samples=600, rng=np.random.default_rng(0))
    rest_poses, sites, checked = [], [], []
    for (R, prob), s in zip(cands, settled):
        rpy = [float(v) for v in RollPitchYaw(RotationMatrix(R)).vector()]
        ok = s["turn_deg"] < SETTLE_MAX_DEG
        X = _rest_X(model, rpy)
        idx = antipodal.grasps_in_world(gt.transformed(X), _down, [(model, X)]) if len(gt) else np.zeros(0, int)
        checked.append({"rpy": rpy, "probability": round(prob, 4), **s, "stable": ok, "top_down_grasps": int(len(idx))})
        if not ok or not len(idx) or len(rest_poses) >= MAX_REST_POSES:
            continue  # a protocol pose must stay put and offer a grasp from above
        rest_poses.append({"name": f"rest_{len(rest_poses)}", "rpy": rpy, "probability": round(prob, 4),
                           "top_down_grasps": int(len(idx)), **s})
        # grasp sites for the scripted pick: executable top-down here, near the COM, high up
        if len(idx):
            c = gt.center[idx] @ X[:3, :3].T + X[:3, 3]
            score = c[:, 2] - 0.5 * np.linalg.norm(c[:, :2] - X[:2, 3], axis=1) - 0.3 * gt.width[idx]
            for j in idx[np.argsort(-score)[:3]]:
                sites.append({"p_O": gt.center[j].tolist(), "axis_O": gt.axis[j].tolist(), "width": float(gt.width[j])})
    t_gt = time.perf_counter() - t_gt
    if not any(c["stable"] for c in checked):
        raise ObjectImportError(f"{source}: no rest pose stays put when dropped on the table (each turned "
                                f"> {SETTLE_MAX_DEG:g} deg): {[c['turn_deg'] for c in checked]}")
    if not rest_poses:
        raise ObjectImportError(f"{source}: no graspable rest pose: in every rest pose the object is larger than the "
                                f"gripper's {2 * assets.GRIPPER_MAX_Q * 100:.0f} cm opening (or offers no antipodal "
                                f"pair the fingers can reach from above); it is {size[0] * 100:.1f} x "
                                f"{size[1] * 100:.1f} x {size[2] * 100:.1f} cm")
    meta.update({"rest_poses": rest_poses, "rest_candidates": checked, "grasp_sites": sites,
                 "antipodal_grasps": int(len(gt)), "fits_gripper": True,
                 "import_s": round(time.perf_counter() - t0, 2),
                 "timing_s": {"decomposition": round(t_decomp, 2), "rest_poses": round(t_rest, 2),
                              "ground_truth": round(t_gt, 2)}})
    np.savez(out / "grasps.npz", center=gt.center, axis=gt.axis, width=gt.width)
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    return meta
