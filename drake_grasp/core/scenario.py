"""Typed scenario configuration, loaded from YAML with Drake's yaml_load_typed.

A scenario says what stands in the cell (objects and where), how the plant is simulated and what
the wrist camera is. Every error names the file and the field: `ScenarioError`.

`plant:` is Drake's MultibodyPlantConfig (its field names are the ones scenario files always used:
time_step, discrete_contact_approximation, contact_model; the rest of Drake's fields now work too).
`camera:` keeps the project's names (fx, cx, depth_min, enabled, depth_noise ...): it is laid over
the cell's Drake sensors.CameraConfig by `CameraConfig.to_drake` (core.cell builds the camera).
"""


import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import cv2
import numpy as np
import yaml  # PyYAML: a syntax check first, which reports line numbers
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems import sensors

from drake_grasp.core import objects
from drake_grasp.core.assets import MARKER_IDS, TABLE_CENTER, TABLE_SIZE
from drake_grasp.core.cell import typed_load_error
from drake_grasp.core.errors import DrakeGraspError


class ScenarioError(DrakeGraspError, ValueError):
    """A scenario that cannot be used; the message names the source (file) and the field."""


@dataclass
class ObjectPlacement:
    """One object on the table.

    name: catalogue name (cube, cylinder, sphere, banana, drill) or an object library entry
      (`drake-grasp object list`). Required unless `file` is given.
    file: a mesh (OBJ, STL, PLY) or single-body SDF/URDF file instead of a name, relative to the
      scenario file; imported once per content hash (core.library). With it: scale (file units ->
      metres), mass (kg) or density (kg/m^3), mu (friction).
    pose: the catalogue rest pose, by name or index ("" = the first).
    xy: world x, y of the object origin in metres; omitted = random inside the workspace (seeded).
    yaw_deg: rotation about world z; omitted = the catalogue pose's yaw (random if xy is random).
    """

    name: str = ""
    pose: str = ""
    xy: Optional[list[float]] = None
    yaw_deg: Optional[float] = None
    file: str = ""
    scale: float = 1.0
    mass: Optional[float] = None
    density: Optional[float] = None
    mu: Optional[float] = None


@dataclass
class WorkspaceConfig:
    """Definition 2.1: the square where the object under test is placed (centre in world, metres)."""

    center: list[float] = field(default_factory=lambda: [0.26, 0.0])
    size: float = 0.15


@dataclass
class MarkerConfig:
    """One ArUco plate: marker id (DICT_4X4_50; plates exist for ids 0-3, core.assets.MARKER_IDS) and the pose of its
    marker frame (OpenCV convention: x right, y up on the marker, z out of its face) in the world."""

    id: int = 0
    xyz: list[float] = field(default_factory=lambda: [0.26, -0.13, 0.003])
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


def _default_markers() -> list:
    # A ring 13 cm from the workspace centre, at -90, +90, +30 and -30 degrees (0 = away from the
    # robot): the perpendicular view sees 0 and 1, the right view 1 and 2, the left view 0 and 3,
    # so an object that hides one plate leaves another.
    return [MarkerConfig(0, [0.26, -0.13, 0.003]), MarkerConfig(1, [0.26, 0.13, 0.003]),
            MarkerConfig(2, [0.3726, 0.065, 0.003]), MarkerConfig(3, [0.3726, -0.065, 0.003])]


@dataclass
class CameraConfig:
    """The wrist RGB-D camera (RealSense D435-like colour stream with aligned depth).

    fx, fy, cx, cy in pixels; fx = fy = 615 at 640x480 is the D435 colour imager (~55 deg HFOV).
    """

    enabled: bool = True
    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    depth_min: float = 0.10
    depth_max: float = 3.0
    # RealSense-like depth noise (core.camera.DepthNoiseModel): off for unit tests, on in
    # experiments and the calibrate/capture commands.
    depth_noise: bool = False

    def to_drake(self, base: sensors.CameraConfig) -> sensors.CameraConfig:
        """`base` (a cell's camera: pose, renderer, name, images) with these intrinsics and depth range."""
        cfg = copy.deepcopy(base)
        cfg.width, cfg.height = int(self.width), int(self.height)
        cfg.focal = sensors.CameraConfig.FocalLength(x=float(self.fx), y=float(self.fy))
        cfg.center_x, cfg.center_y = float(self.cx), float(self.cy)
        cfg.z_near, cfg.z_far = float(self.depth_min), float(self.depth_max)
        return cfg

    @classmethod
    def from_drake(cls, cfg: sensors.CameraConfig, enabled: bool = True, depth_noise: bool = False):
        """The settings of a Drake CameraConfig, in these names."""
        cx, cy = cfg.principal_point()
        return cls(enabled, int(cfg.width), int(cfg.height), float(cfg.focal_x()), float(cfg.focal_y()), float(cx),
                   float(cy), float(cfg.z_near), float(cfg.z_far), depth_noise)


def default_plant_config() -> MultibodyPlantConfig:
    # 10 ms: every catalogue pick holds (slip < 1 mm but for the drill) at > 4x real time; see
    # benchmarks/pick_realtime.py for 2 and 5 ms side by side. (The Niryo cell's plant_config.)
    return MultibodyPlantConfig(time_step=0.01, discrete_contact_approximation="lagged",
                                contact_model="hydroelastic_with_fallback")


@dataclass
class Scenario:
    objects: list[ObjectPlacement] = field(default_factory=list)
    seed: int = 0
    workspace: WorkspaceConfig = field(default_factory=WorkspaceConfig)
    markers: list[MarkerConfig] = field(default_factory=_default_markers)
    camera: CameraConfig = field(default_factory=CameraConfig)
    plant: MultibodyPlantConfig = field(default_factory=default_plant_config)
    # Joint configuration (rad) the arm starts in; default: the perpendicular grasp detection pose.
    initial_arm_positions: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0, -1.57, 0.0])


_REQUIRED = {"objects[]": ("name",)}
_CONTACT_APPROXIMATIONS = ("sap", "lagged", "similar")
_CONTACT_MODELS = ("hydroelastic_with_fallback", "hydroelastic", "point")


def load_scenario(path: str | Path | None = None, *, data: str | None = None) -> Scenario:
    """Loads and validates a scenario from a YAML file (or a YAML string via `data`)."""
    source = str(path) if path is not None else "<string>"
    if (path is None) == (data is None):
        raise ScenarioError("load_scenario needs exactly one of a path or data")
    if path is not None:
        try:
            data = Path(path).read_text(encoding="utf-8")
        except OSError as e:
            raise ScenarioError(f"{source}: cannot read scenario file ({e.strerror})") from None
        except UnicodeDecodeError as e:
            raise ScenarioError(f"{source}: not UTF-8 text (byte {e.start}: {e.reason}); a scenario is a YAML file") from None
    try:
        raw = yaml.safe_load(data)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e)
        raise ScenarioError(f"{source}: malformed YAML{where}: {problem}") from None
    if raw is None:  # an empty file: the default scenario (no object)
        raw, data = {}, "{}"
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: the top level must be a mapping of fields, not {type(raw).__name__}")
    for i, o in enumerate(raw.get("objects") or []):
        if not isinstance(o, dict):
            raise ScenarioError(f"{source}: field objects[{i}] must be a mapping with at least 'name'")
        for key in _REQUIRED["objects[]"]:
            if key not in o and "file" not in o:
                raise ScenarioError(f"{source}: field objects[{i}].{key} is missing (required, or give a file)")
    try:
        scenario = yaml_load_typed(schema=Scenario, data=data, allow_schema_with_no_yaml=True)
    except Exception as e:  # noqa: BLE001 - yaml_load_typed names an unknown field; typed_load_error a bad value's
        raise ScenarioError(f"{source}: {typed_load_error(Scenario, data, raw, e)}") from None
    resolve_object_files(scenario, source, Path(path).parent if path is not None else None)
    validate(scenario, source)
    if len(scenario.objects) > 1:  # random spots that cannot all be found: said now, with the file
        try:
            resolve_placements(scenario)
        except ScenarioError as e:
            raise ScenarioError(f"{source}: {e}") from None
    return scenario


def resolve_object_files(s: Scenario, source: str = "<scenario>", base=None) -> None:
    """Each placement given by `file` gets the name of its import (core.library; imported once per
    content hash); ScenarioError names the field when the file cannot be imported."""
    from drake_grasp.core import library
    from drake_grasp.core.mesh_import import ImportOptions

    for i, o in enumerate(s.objects):
        if not o.file:
            continue
        try:
            o.name = library.resolve(o.file, ImportOptions(scale=o.scale, mass=o.mass, density=o.density, mu=o.mu),
                                     base=base)
        except DrakeGraspError as e:
            raise ScenarioError(f"{source}: field objects[{i}].file: {e}") from None


def validate(s: Scenario, source: str = "<scenario>") -> None:
    """Checks values (catalogue names, poses, workspace bounds); raises ScenarioError."""

    def fail(fld: str, msg: str):
        raise ScenarioError(f"{source}: field {fld}: {msg}")

    def finite(fld: str, values):
        vals = list(values) if isinstance(values, (list, tuple)) else [values]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            fail(fld, f"{values} is not finite" if len(vals) == 1 else f"{values} has a value that is not a finite number")

    if len(s.workspace.center) != 2:
        fail("workspace.center", f"needs 2 numbers (x, y), got {s.workspace.center}")
    finite("workspace.center", s.workspace.center)
    finite("workspace.size", s.workspace.size)
    if not 0.02 <= s.workspace.size <= 0.5:
        fail("workspace.size", f"{s.workspace.size} m is outside 0.02..0.5 m")
    if not on_table(s.workspace.center, s.workspace.size / 2):
        fail("workspace", f"the {s.workspace.size * 100:.0f} cm square at ({s.workspace.center[0]:.3f}, "
                          f"{s.workspace.center[1]:.3f}) is not on the table (x {TABLE_X[0]:.2f}..{TABLE_X[1]:.2f}, "
                          f"y {TABLE_Y[0]:.2f}..{TABLE_Y[1]:.2f} m)")
    if math.hypot(*s.workspace.center) > REACH_M:
        fail("workspace.center", f"({s.workspace.center[0]:.3f}, {s.workspace.center[1]:.3f}) is "
                                 f"{math.hypot(*s.workspace.center):.2f} m from the arm's base, beyond its {REACH_M} m reach")

    seen = set()
    for i, m in enumerate(s.markers):
        if len(m.xyz) != 3 or len(m.rpy_deg) != 3:
            fail(f"markers[{i}]", "xyz and rpy_deg need 3 numbers each")
        finite(f"markers[{i}].xyz", m.xyz)
        finite(f"markers[{i}].rpy_deg", m.rpy_deg)
        if m.id not in MARKER_IDS:
            fail(f"markers[{i}].id", f"no plate model for marker id {m.id}; available: {list(MARKER_IDS)}")
        if m.id in seen:
            fail(f"markers[{i}].id", f"marker id {m.id} is used twice")
        seen.add(m.id)
    if len(s.initial_arm_positions) != 6:
        fail("initial_arm_positions", f"needs 6 joint angles, got {len(s.initial_arm_positions)}")
    finite("initial_arm_positions", s.initial_arm_positions)
    if not 0 < s.plant.time_step <= 0.02:  # (NaN fails this too)
        fail("plant.time_step", f"{s.plant.time_step} s is outside (0, 0.02]")
    if s.plant.discrete_contact_approximation not in _CONTACT_APPROXIMATIONS:
        fail("plant.discrete_contact_approximation", f"{s.plant.discrete_contact_approximation!r} is not one of {_CONTACT_APPROXIMATIONS}")
    if s.plant.contact_model not in _CONTACT_MODELS:
        fail("plant.contact_model", f"{s.plant.contact_model!r} is not one of {_CONTACT_MODELS}")
    c = s.camera
    for name in ("fx", "fy", "cx", "cy", "depth_min", "depth_max"):
        finite(f"camera.{name}", getattr(c, name))
    if c.width <= 0 or c.height <= 0 or c.fx <= 0 or c.fy <= 0:
        fail("camera", f"width, height, fx, fy must be positive (got {c.width}x{c.height}, fx={c.fx}, fy={c.fy})")
    if not 0 < c.depth_min < c.depth_max:
        fail("camera", f"need 0 < depth_min < depth_max (got {c.depth_min}, {c.depth_max})")
    for i, o in enumerate(s.objects):
        if not o.name:
            fail(f"objects[{i}].name", "is missing (required)")
        if o.name not in objects.CATALOGUE:
            try:
                objects.get_object(o.name)
            except ValueError:
                fail(f"objects[{i}].name", f"unknown object {o.name!r}; the catalogue has {list(objects.CATALOGUE)} "
                                           f"and the object library ({objects.objects_dir()}) has no such entry")
        try:
            objects.get_object(o.name).rest_pose(o.pose or 0)
        except ValueError as e:
            fail(f"objects[{i}].pose", str(e))
        if o.yaw_deg is not None:
            finite(f"objects[{i}].yaw_deg", o.yaw_deg)
        if o.xy is not None:
            if len(o.xy) != 2:
                fail(f"objects[{i}].xy", f"needs 2 numbers (x, y), got {o.xy}")
            finite(f"objects[{i}].xy", o.xy)
            if not in_workspace(s.workspace, o.xy):
                fail(
                    f"objects[{i}].xy",
                    f"({o.xy[0]:.3f}, {o.xy[1]:.3f}) is outside the {s.workspace.size * 100:.0f} cm workspace "
                    f"centred at ({s.workspace.center[0]:.3f}, {s.workspace.center[1]:.3f})",
                )


    fixed = [(i, o) for i, o in enumerate(s.objects) if o.xy is not None]
    for a in range(len(fixed)):
        for b in range(a + 1, len(fixed)):
            (i, oi), (j, oj) = fixed[a], fixed[b]
            if footprints_overlap(footprint(oi), footprint(oj)):
                fail(f"objects[{j}].xy", f"{oj.name} at ({oj.xy[0]:.3f}, {oj.xy[1]:.3f}) overlaps objects[{i}] "
                                         f"({oi.name} at ({oi.xy[0]:.3f}, {oi.xy[1]:.3f})) on the table")


# the table (core.assets: TABLE_SIZE about TABLE_CENTER) and the Niryo One's reach (440 mm)
TABLE_X = (TABLE_CENTER[0] - TABLE_SIZE[0] / 2, TABLE_CENTER[0] + TABLE_SIZE[0] / 2)
TABLE_Y = (TABLE_CENTER[1] - TABLE_SIZE[1] / 2, TABLE_CENTER[1] + TABLE_SIZE[1] / 2)
REACH_M = 0.44


def on_table(xy, half: float = 0.0) -> bool:
    return TABLE_X[0] <= xy[0] - half and xy[0] + half <= TABLE_X[1] and TABLE_Y[0] <= xy[1] - half and xy[1] + half <= TABLE_Y[1]


def footprint(o: "ObjectPlacement", xy=None, yaw_deg=None) -> np.ndarray:
    """The object's footprint on the table at its placement: the convex hull (K, 2) of its surface
    points in its rest pose, turned by its yaw, at xy (world, metres)."""
    model = objects.get_object(o.name)
    rest = model.rest_pose(o.pose or 0)
    yaw = math.radians((rest.yaw_deg if o.yaw_deg is None else o.yaw_deg) if yaw_deg is None else yaw_deg)
    pts = (model.surface_points() @ objects._rpy_matrix(rest.rpy).T)[:, :2]
    c, s_ = math.cos(yaw), math.sin(yaw)
    pts = pts @ np.array([[c, s_], [-s_, c]]) + np.asarray(o.xy if xy is None else xy, dtype=float)
    return cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)


def footprints_overlap(a: np.ndarray, b: np.ndarray, min_area_m2: float = 1e-6) -> bool:
    """Whether two convex footprints share more than `min_area_m2` (1 mm x 1 mm: touching is fine)."""
    area, _ = cv2.intersectConvexConvex((a * 1000).astype(np.float32), (b * 1000).astype(np.float32))
    return area * 1e-6 > min_area_m2


def in_workspace(ws: WorkspaceConfig, xy) -> bool:
    half = ws.size / 2 + 1e-9
    return abs(xy[0] - ws.center[0]) <= half and abs(xy[1] - ws.center[1]) <= half


@dataclass(frozen=True)
class ResolvedPlacement:
    """An object placement with every random choice made: world pose of the object frame O."""

    name: str
    pose_name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]  # applied as: rest rotation, then yaw about world z


def resolve_placements(s: Scenario, rng: np.random.Generator | None = None) -> list[ResolvedPlacement]:
    """Turns scenario placements into world poses; random positions come from the scenario seed.

    A random placement keeps the object's footprint inside the workspace, as far as its rest
    footprint (radius around O) allows.
    """
    rng = rng or np.random.default_rng(s.seed)
    out, placed = [], []
    for i, o in enumerate(s.objects):
        model = objects.get_object(o.name)
        rest = model.rest_pose(o.pose or 0)
        yaw = rest.yaw_deg if o.yaw_deg is None else o.yaw_deg
        if o.xy is None:
            pts = model.surface_points() @ objects._rpy_matrix(rest.rpy).T
            reach = float(np.max(np.linalg.norm(pts[:, :2], axis=1)))
            half = max(s.workspace.size / 2 - reach, 0.0)
            for _attempt in range(50):  # a spot clear of the objects placed before (one object: the first draw)
                xy = np.asarray(s.workspace.center) + rng.uniform(-half, half, size=2)
                if o.yaw_deg is None:
                    yaw = float(rng.uniform(-180.0, 180.0))
                here = footprint(o, xy, yaw) if placed else None
                if not placed or not any(footprints_overlap(here, f) for f in placed):
                    break
            else:
                raise ScenarioError(f"field objects[{i}]: no spot in the {s.workspace.size * 100:.0f} cm workspace keeps "
                                    f"{o.name} clear of the {len(placed)} objects placed before it; give it an xy "
                                    "or a larger workspace.size")
        else:
            xy = np.asarray(o.xy, dtype=float)
        placed.append(footprint(o, xy, yaw))
        R = RotationMatrix.MakeZRotation(math.radians(yaw)) @ RotationMatrix(RollPitchYaw(rest.rpy))
        z = model.rest_height(rest.rpy) + 0.0005  # dropped from half a millimetre
        rpy = RollPitchYaw(R).vector()
        out.append(ResolvedPlacement(o.name, rest.name, (float(xy[0]), float(xy[1]), z), tuple(float(v) for v in rpy)))
    return out


def scenario_for_object(
    name: str,
    pose: int | str = 0,
    seed: int = 0,
    jitter_m: float = 0.0,
    jitter_deg: float = 0.0,
    **overrides,
) -> Scenario:
    """A one-object scenario at the catalogue pose (offset from the workspace centre).

    jitter_m, jitter_deg: uniform position and yaw jitter drawn from `seed` (0 = exact pose), the
    way repeated trials of one scene differ on a real table.
    """
    model = objects.get_object(name)
    rest = model.rest_pose(pose)
    s = Scenario(seed=seed, **overrides)
    rng = np.random.default_rng(seed)
    dx, dy = rng.uniform(-jitter_m, jitter_m, size=2) if jitter_m > 0 else (0.0, 0.0)
    dyaw = float(rng.uniform(-jitter_deg, jitter_deg)) if jitter_deg > 0 else 0.0
    xy = [s.workspace.center[0] + rest.dxy[0] + float(dx), s.workspace.center[1] + rest.dxy[1] + float(dy)]
    s.objects = [ObjectPlacement(name=name, pose=rest.name, xy=xy, yaw_deg=rest.yaw_deg + dyaw)]
    validate(s, f"object {name!r} pose {rest.name!r}")
    return s

