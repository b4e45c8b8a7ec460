"""A render-only scene for generating data: the Niryo cell's table, the scenario's workspace square
and marker plates (the same model directives as the station's) and a pool of objects that are moved
into view (or parked out of sight) per sample; the camera is posed per sample through its context
parameter. Nothing is simulated: placements rest on the table by
construction (support height of the chosen orientation), and never overlap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import PerceptionProperties, Role, RoleAssign
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import RgbdSensor

from drake_grasp.core import assets
from drake_grasp.core.cell import ensure_renderer, make_parser
from drake_grasp.core.objects import CATALOGUE, ObjectModel, _rpy_matrix, get_object
from drake_grasp.core.shapes import procedural_shapes, split_shapes
from drake_grasp.core.camera import CameraModel, DepthNoiseModel
from drake_grasp.core.scenario import Scenario
from drake_grasp.core.station import niryo_cell, scenario_directives

PARK_Z = -2.0  # unused objects wait under the floor, out of every view
AXIS_ORIENTATIONS = ((0.0, 0.0, 0.0), (math.pi / 2, 0.0, 0.0), (0.0, math.pi / 2, 0.0), (math.pi, 0.0, 0.0))


@dataclass
class Placed:
    model: ObjectModel
    key: str
    X_WO: np.ndarray  # 4x4


class SceneRenderer:
    """render_parked=False: parked objects are also taken out of the renderer (their perception
    role removed in the context, given back by `show`), so that a view renders only what is in it;
    for views whose depth range ends above PARK_Z (a parked object is then no pixel of theirs),
    the images are those of the default."""

    def __init__(self, pool: dict[str, ObjectModel], scenario: Scenario | None = None, render_parked: bool = True):
        scenario = scenario or Scenario()
        self.scenario = scenario
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        parser = make_parser(plant)
        cell = niryo_cell()  # its fixtures (the table) and camera settings, without the robot
        ProcessModelDirectives(ModelDirectives(directives=[*cell.fixtures, *scenario_directives(scenario)]),
                               plant, parser)
        self.pool = dict(pool)
        self._bodies = {}
        for key, model in self.pool.items():
            sdf = assets.object_sdf(model).replace(f'<model name="{model.name}">', f'<model name="{key}">')
            inst = parser.AddModelsFromString(sdf, "sdf")[0]
            self._bodies[key] = plant.GetBodyByName("body", inst)
        plant.Finalize()
        camera = scenario.camera.to_drake(cell.camera)
        ensure_renderer(scene_graph, camera)
        color, depth = camera.MakeCameras()
        self.sensor = builder.AddSystem(RgbdSensor(scene_graph.world_frame_id(), RigidTransform(), color, depth))
        builder.Connect(scene_graph.get_query_output_port(), self.sensor.query_object_input_port())
        self.diagram = builder.Build()
        self.plant = plant
        self.context = self.diagram.CreateDefaultContext()
        self._plant_ctx = plant.GetMyMutableContextFromRoot(self.context)
        self._sensor_ctx = self.sensor.GetMyMutableContextFromRoot(self.context)
        self.camera = CameraModel.from_sensor(self.sensor)
        self.noise = DepthNoiseModel()
        for key in self.pool:
            self._park(key)
        self._shown: set = set()  # the keys whose bodies are in view (not parked)
        self._render_parked = render_parked
        self._scene_graph, self._sg_ctx = scene_graph, scene_graph.GetMyMutableContextFromRoot(self.context)
        inspector = scene_graph.model_inspector()
        self._perception = {key: [(g, PerceptionProperties(inspector.GetPerceptionProperties(g)))
                                  for g in inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(b.index()),
                                                                   Role.kPerception)]
                            for key, b in self._bodies.items()}
        self._rendered = set(self.pool)  # the keys whose geometry the renderer has

    def _park(self, key: str):
        k = list(self.pool).index(key)
        self.plant.SetFreeBodyPose(self._plant_ctx, self._bodies[key], RigidTransform([k * 0.5, 0.0, PARK_Z]))

    def render(self, placed: list[Placed], X_WC: RigidTransform, rng: np.random.Generator | None = None,
               noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """RGB (H, W, 3) uint8 and depth (H, W) float32 of the placed objects seen from X_WC."""
        if self._render_parked:
            for key in self.pool:
                self._park(key)
            for p in placed:
                self.plant.SetFreeBodyPose(self._plant_ctx, self._bodies[p.key], RigidTransform(p.X_WO))
        else:
            self.show(placed)
        self.sensor.SetX_PB(self._sensor_ctx, X_WC)
        rgb = np.array(self.sensor.color_image_output_port().Eval(self._sensor_ctx).data[:, :, :3])
        depth = np.array(self.sensor.depth_image_32F_output_port().Eval(self._sensor_ctx).data[:, :, 0])
        if noise:
            depth = self.noise.apply(depth, rng or np.random.default_rng(0))
        self._shown = {p.key for p in placed}
        return rgb, depth

    def show(self, placed: list[Placed]) -> None:
        """Puts the placed objects in view and parks the others (only those shown before move):
        a scene seen from several poses is set once (`render_depth`)."""
        for key in self._shown - {p.key for p in placed}:
            self._park(key)
        for p in placed:
            self.plant.SetFreeBodyPose(self._plant_ctx, self._bodies[p.key], RigidTransform(p.X_WO))
        self._shown = {p.key for p in placed}
        if not self._render_parked:
            source = self.plant.get_source_id()
            for key in self._rendered - self._shown:
                for g, _ in self._perception[key]:
                    self._scene_graph.RemoveRole(self._sg_ctx, source, g, Role.kPerception)
            for key in self._shown - self._rendered:
                for g, props in self._perception[key]:
                    self._scene_graph.AssignRole(self._sg_ctx, source, g, props, RoleAssign.kNew)
            self._rendered = set(self._shown)

    def render_depth(self, X_WC: RigidTransform, rng: np.random.Generator | None = None,
                     noise: bool = True) -> np.ndarray:
        """Depth (H, W) float32 of the scene `show` set, seen from X_WC: the depth `render` gives
        for it, without rendering the RGB image."""
        self.sensor.SetX_PB(self._sensor_ctx, X_WC)
        depth = np.array(self.sensor.depth_image_32F_output_port().Eval(self._sensor_ctx).data[:, :, 0])
        if noise:
            depth = self.noise.apply(depth, rng or np.random.default_rng(0))
        return depth


_SURFACE: dict = {}


def surface_points(model: ObjectModel) -> np.ndarray:
    """model.surface_points() (read-only), computed once per model object: drawing a scene asks
    for it hundreds of times."""
    hit = _SURFACE.get(id(model))
    if hit is None or hit[0] is not model:
        if len(_SURFACE) > 4096:
            _SURFACE.clear()
        pts = model.surface_points()
        pts.setflags(write=False)
        hit = _SURFACE[id(model)] = (model, pts)
    return hit[1]


def resting_pose(model: ObjectModel, rpy, yaw: float, xy) -> np.ndarray:
    """X_WO of the model resting on the table with orientation rpy (then yaw about world z)."""
    R0 = _rpy_matrix(rpy)
    z = -float((surface_points(model) @ R0.T)[:, 2].min())
    Rz = _rpy_matrix((0.0, 0.0, yaw))
    X = np.eye(4)
    X[:3, :3] = Rz @ R0
    X[:3, 3] = [xy[0], xy[1], z + 0.0002]
    return X


def footprint_radius(model: ObjectModel, X_WO: np.ndarray) -> float:
    pts = surface_points(model) @ X_WO[:3, :3].T
    return float(np.max(np.linalg.norm(pts[:, :2], axis=1)))


def look_at(eye, target, roll: float = 0.0) -> RigidTransform:
    """Camera pose (OpenCV axes: z toward target) at `eye`, rotated `roll` about its optical axis."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    up = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z]) @ RotationMatrix.MakeZRotation(roll).matrix()
    return RigidTransform(RotationMatrix(R), eye)


# the catalogue objects' scales in the training scenes of both networks
CATALOGUE_SCALES = (0.85, 1.0, 1.15)


def given_pool(objects) -> dict:
    """key -> ObjectModel of the given catalogue names or object library entries, each placed in its
    rest poses ("name@1")."""
    return {f"{name}@1": get_object(name) for name in objects}


def object_pools(scales=(1.0,), objects=()) -> tuple[dict, dict]:
    """(seen, unseen) object pools, key -> ObjectModel: the catalogue objects at each of `scales`
    ("name@scale": placed in their catalogue rest poses) and the training procedural shapes; the
    held-out procedural shapes (never in training data). Given `objects` (a dataset's --objects):
    those alone (given_pool), with no unseen pool."""
    if objects:
        return given_pool(objects), {}
    train, held = split_shapes(procedural_shapes())
    seen = {f"{m.name}@{k:g}": m.scaled(k) for m in CATALOGUE.values() for k in scales}
    seen.update({m.name: m for m in train})
    unseen = {m.name: m for m in held}
    return seen, unseen


def pool_entries(keys, scales=CATALOGUE_SCALES) -> dict:
    """key -> ObjectModel for exactly these keys of the default pools (object_pools(scales), seen
    and unseen), in their order; ValueError naming every key that is not in them."""
    seen, unseen = object_pools(scales)
    pool = {**seen, **unseen}
    bad = [k for k in keys if k not in pool]
    if bad:
        raise ValueError(f"not in the pool: {' '.join(bad)} (keys such as cube@1, box_00)")
    return {k: pool[k] for k in keys}


def orientations(key: str, model: ObjectModel) -> list:
    """The orientations (rpy) place_objects draws for a pool key: a catalogue or library key
    ("name@scale") its model's rest poses, a procedural shape one of AXIS_ORIENTATIONS."""
    if "@" in key:
        return [rest.rpy for rest in model.rest_poses]
    return list(AXIS_ORIENTATIONS)


def place_objects(rng, keys, n, pool, ws_center, ws_half) -> list:
    """Up to `n` distinct objects of `pool` (key -> ObjectModel; keys drawn from `keys`) resting on the
    table within `ws_half` of `ws_center`, their footprints apart: a catalogue key ("name@scale")
    in one of its rest poses, a shape on one of its axes; random yaw."""
    placed = []
    for _ in range(n):
        for _attempt in range(30):
            key = keys[int(rng.integers(len(keys)))]
            if any(p.key == key for p in placed):
                continue
            model = pool[key]
            options = orientations(key, model)
            rpy = options[int(rng.integers(len(options)))]
            X = resting_pose(model, rpy, float(rng.uniform(-math.pi, math.pi)), (0.0, 0.0))
            r = footprint_radius(model, X)
            half = max(ws_half - r * 0.5, 0.0)
            xy = np.asarray(ws_center) + rng.uniform(-half, half, 2)
            if all(np.linalg.norm(xy - p.X_WO[:2, 3]) > r + footprint_radius(p.model, p.X_WO) + 0.004 for p in placed):
                X[:2, 3] = xy
                placed.append(Placed(model, key, X))
                break
    return placed
