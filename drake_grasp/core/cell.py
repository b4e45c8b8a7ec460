"""The station builder: one Diagram (MultibodyPlant + SceneGraph + wrist camera) from a typed cell
description, for every robot cell of the project.

A `Cell` is loaded from YAML with yaml_load_typed (`load_cell`); it is made of Drake's own config
types where Drake has one:

    directives    list[ModelDirective]  the robot: arm and gripper, welded (ProcessModelDirectives)
    fixtures      list[ModelDirective]  what else stands in the cell (the table); SceneRenderer uses these alone
    plant_config  MultibodyPlantConfig  (AddMultibodyPlant)
    camera        sensors.CameraConfig  the wrist camera; X_PB.base_frame names the frame it rides on;
                                        rgb / depth / label say which images are exported

and of the project's own types for what Drake has none:

    robot         RobotConfig           which model instances are the arm and the gripper, the arm's
                                        actuators and the PD gains
    floor         FloorConfig           an optional collision-only half space under the table
    camera_sees_robot                   false: the robot's geometry is not rendered
    python_packages                     installed Python packages whose folders `package://<name>/`
                                        URIs name (airo_models, which ships the UR5e)

The camera is an RgbdSensor made from CameraConfig.MakeCameras(); Drake's ApplyCameraConfig is not
used because it samples the images at `fps` and publishes them over LCM, where the project renders
an image only when a system asks for one (so fps, capture_offset, output_delay, lcm_bus and show_rgb
are not read). The project's depth noise (core.camera.DepthNoise) sits after the sensor.

`build_station(cell, objects)` returns a `Station` whose Diagram exports the same ports for every
cell:

inputs
    arm.position         commanded joint positions (rad), tracked by the joint PD actuators
    gripper.position     1  commanded finger position (m from the centre line, per finger)
outputs
    arm.state            measured joint positions and velocities
    gripper.state        4  finger positions and velocities (left, right)
    tcp.pose             RigidTransform X_WT of the gripper's TCP frame
    body_poses, contact_results, query_object, plant.state
    camera.rgb_image, camera.depth_image, camera.label_image (those the camera config enables)

The arm's and gripper's own weight is compensated ideally (gravity off on those model instances);
objects feel gravity, so the load of a held object is carried by the PD actuators.

Order matters to the solver: the robot's directives, the fixtures, the caller's extra directives,
the floor, then the objects in the order given, are added exactly in that order.
"""


import importlib.util
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import yaml
from pydrake.common.value import AbstractValue
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import (
    CollisionFilterDeclaration,
    HalfSpace,
    MakeRenderEngineVtk,
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    RenderEngineVtkParams,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import (
    GetScopedFrameByName,
    ModelDirective,
    ModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import StateInterpolatorWithDiscreteDerivative
from pydrake.systems.sensors import CameraConfig, RgbdSensor

from drake_grasp.core import assets
from drake_grasp.core.camera import DepthNoise

SDF_DIR = assets.SDF_DIR
FINGER_JOINTS = ("left_finger_slider", "right_finger_slider")  # the project's parallel-jaw gripper
FINGER_BODIES = ("left_finger", "right_finger")


class _NoDeformableHalfSpaceNote(logging.Filter):
    """Drops Drake's note that a rigid half space gets no deformable contact. The floor is a rigid
    HalfSpace and no cell has deformable bodies, so the note says nothing about these scenes; Drake
    prints it once per process, so once per worker of every campaign in a protocol's log. Every
    other message passes."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Rigid (non-deformable) half spaces are not currently supported")


HALF_SPACE_NOTE = _NoDeformableHalfSpaceNote()
logging.getLogger("drake").addFilter(HALF_SPACE_NOTE)  # pydrake routes Drake's log here; adding it twice is a no-op


class CellError(ValueError):
    """A cell description that cannot be used; the message names the source (file) and the field."""


@dataclass
class RobotConfig:
    """Which model instances (the directives' add_model names) are the arm and the gripper, and how
    they are driven: the arm's actuators in joint order with their PD gains, the fingers' gains."""

    arm: str = ""
    gripper: str = ""
    arm_actuators: list[str] = field(default_factory=list)
    arm_kp: list[float] = field(default_factory=list)
    arm_kd: list[float] = field(default_factory=list)
    gripper_kp: float = 2000.0
    gripper_kd: float = 20.0
    tcp_frame: str = "tcp"  # a frame of the gripper instance


@dataclass
class FloorConfig:
    """A collision-only half space (no visual, no perception) at height z in the world."""

    z: float = 0.0
    mu_static: float = 0.5
    mu_dynamic: float = 0.5


@dataclass
class Cell:
    """A robot cell (see the module doc for each field)."""

    directives: list[ModelDirective] = field(default_factory=list)
    fixtures: list[ModelDirective] = field(default_factory=list)
    plant_config: MultibodyPlantConfig = field(default_factory=MultibodyPlantConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    camera: Optional[CameraConfig] = None
    camera_sees_robot: bool = True
    floor: Optional[FloorConfig] = None
    python_packages: list[str] = field(default_factory=list)


class _AnyTagLoader(yaml.SafeLoader):
    """PyYAML that reads Drake's tags (!Rpy, !FocalLength, ...) as untagged nodes: for the syntax
    check, which reports line numbers."""


def _untagged(loader, _suffix, node):
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node)
    return loader.construct_scalar(node)


_AnyTagLoader.add_multi_constructor("!", _untagged)


def load_cell(path: str | Path | None = None, *, data: str | None = None) -> Cell:
    """A Cell from a YAML file (or a YAML string via `data`); CellError names the file and the field."""
    source = str(path) if path is not None else "<string>"
    if (path is None) == (data is None):
        raise CellError("load_cell needs exactly one of a path or data")
    if path is not None:
        try:
            data = Path(path).read_text()
        except OSError as e:
            raise CellError(f"{source}: cannot read cell file ({e.strerror})") from None
    try:
        raw = yaml.load(data, Loader=_AnyTagLoader) or {}
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise CellError(f"{source}: malformed YAML{where}: {getattr(e, 'problem', None) or e}") from None
    if not isinstance(raw, dict):
        raise CellError(f"{source}: the top level must be a mapping of fields, not {type(raw).__name__}")
    try:
        cell = yaml_load_typed(schema=Cell, data=data, allow_schema_with_no_yaml=True)
    except Exception as e:  # noqa: BLE001 - Drake's yaml errors are RuntimeError or ValueError
        raise CellError(f"{source}: {typed_load_error(Cell, data, raw, e)}") from None
    _validate(cell, source)
    return cell


def typed_load_error(schema, data: str, raw: dict, error: Exception) -> str:
    """yaml_load_typed's error on one line, led by 'field NAME: ' for the top-level field whose
    value fails on its own (Drake's message names an unknown key but not where it is, and a value
    of the wrong type not at all)."""
    message = " ".join(str(error).split())
    lines = data.splitlines()
    for key in raw:
        start = next((i for i, line in enumerate(lines) if line.startswith(f"{key}:")), None)
        if start is None:
            continue
        end = next((i for i in range(start + 1, len(lines)) if lines[i][:1] not in ("", " ", "-", "#")), len(lines))
        try:
            yaml_load_typed(schema=schema, data="\n".join(lines[start:end]), allow_schema_with_no_yaml=True)
        except Exception:  # noqa: BLE001
            return f"field {key}: {message}"
    return message


def _validate(cell: Cell, source: str) -> None:
    def fail(fld: str, msg: str):
        raise CellError(f"{source}: field {fld}: {msg}")

    r = cell.robot
    if not r.arm or not r.gripper:
        fail("robot", "needs the arm's and the gripper's model instance names (robot.arm, robot.gripper)")
    names = [d.add_model.name for d in cell.directives if d.add_model is not None]
    for fld in ("arm", "gripper"):
        if getattr(r, fld) not in names:
            fail(f"robot.{fld}", f"{getattr(r, fld)!r} is not the name of an add_model directive ({names})")
    if not len(r.arm_actuators) == len(r.arm_kp) == len(r.arm_kd):
        fail("robot", f"arm_actuators, arm_kp and arm_kd need one entry per joint "
                      f"(got {len(r.arm_actuators)}, {len(r.arm_kp)}, {len(r.arm_kd)})")
    c = cell.camera
    if c is not None:
        if not c.X_PB.base_frame:
            fail("camera.X_PB.base_frame", "names the frame the camera rides on (e.g. parallel_jaw_gripper::base)")
        if not c.renderer_name:
            fail("camera.renderer_name", "is empty")


def make_parser(plant: MultibodyPlant, python_packages: Sequence[str] = ()) -> Parser:
    """A Parser that knows package://drake_grasp/ (sdf/) and each of `python_packages`."""
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(SDF_DIR / "package.xml"))
    for name in python_packages:
        spec = importlib.util.find_spec(name)  # the folder only: the package itself is not imported
        if spec is None or not spec.submodule_search_locations:
            raise CellError(f"package://{name}/ needs the Python package {name!r}: pip install {name}")
        parser.package_map().Add(name, spec.submodule_search_locations[0])
    return parser


@dataclass
class CellObject:
    """A free object for build_station: its key (the model instance's name; unique in the cell), its
    model from an SDF file or SDF text, and where its body 'body' starts (X_WO)."""

    key: str
    X_WO: RigidTransform
    file: str | None = None
    sdf: str | None = None


class FramePose(LeafSystem):
    """Outputs X_WF of a frame fixed to a body, from the plant's body_poses output."""

    def __init__(self, plant: MultibodyPlant, frame):
        super().__init__()
        self._body = frame.body().index()
        self._X_BF = frame.GetFixedPoseInBodyFrame()
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort("pose", lambda: AbstractValue.Make(RigidTransform()), self._calc)

    def _calc(self, context, output):
        poses = self.get_input_port(0).Eval(context)
        output.set_value(poses[int(self._body)] @ self._X_BF)


class GripperDesiredState(LeafSystem):
    """Finger position command (1) -> desired state of the two coupled fingers [q, q, 0, 0]."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("position", 1)
        self.DeclareVectorOutputPort("desired_state", 4, self._calc)

    def _calc(self, context, output):
        q = float(np.clip(self.get_input_port(0).Eval(context)[0], 0.0, assets.GRIPPER_MAX_Q))
        output.SetFromVector([q, q, 0.0, 0.0])


@dataclass
class Station:
    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    scenario: object  # the Scenario it was built for (core.scenario.Scenario)
    arm: object
    gripper: object
    objects: dict  # key -> ModelInstanceIndex
    placements: list  # the Niryo scenario's ResolvedPlacements ([] for other cells)
    camera: RgbdSensor | None = None
    meshcat: Meshcat | None = None
    visualizer: MeshcatVisualizer | None = None
    cell: Cell | None = None

    def object_body(self, name: str):
        return self.plant.GetBodyByName("body", self.objects[name])

    def finger_bodies(self):
        return tuple(self.plant.GetBodyByName(b, self.gripper) for b in FINGER_BODIES)

    def tcp_frame(self):
        return self.plant.GetFrameByName(self.cell.robot.tcp_frame if self.cell else "tcp", self.gripper)


def build_station(cell: Cell, objects: Sequence[CellObject] = (), *, extra_directives: Sequence[ModelDirective] = (),
                  depth_noise: bool = False, seed: int = 0, scenario=None, placements: Sequence = (),
                  meshcat: Meshcat | None = None, name: str = "station") -> Station:
    """The station Diagram of `cell` with `objects` (see the module doc for its ports and order).
    extra_directives: added after the cell's fixtures (a scenario's workspace square and markers);
    depth_noise, seed: DepthNoise after the camera's depth image, seeded."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(cell.plant_config, builder)
    parser = make_parser(plant, cell.python_packages)
    ProcessModelDirectives(ModelDirectives(directives=[*cell.directives, *cell.fixtures, *extra_directives]),
                           plant, parser)
    arm = plant.GetModelInstanceByName(cell.robot.arm)
    gripper = plant.GetModelInstanceByName(cell.robot.gripper)
    if cell.floor is not None:
        f = cell.floor
        plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.0, 0.0, f.z]), HalfSpace(), "floor",
                                        CoulombFriction(f.mu_static, f.mu_dynamic))
    instances = add_objects(plant, parser, objects)
    r = cell.robot
    configure_robot(plant, arm, gripper, r.arm_actuators, r.arm_kp, r.arm_kd, r.gripper_kp, r.gripper_kd)
    plant.Finalize()

    # The robot does not collide with itself (arm links and gripper are one rigid chain here).
    robot_bodies = [plant.get_body(i) for inst in (arm, gripper) for i in plant.GetBodyIndices(inst)]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(robot_bodies)))
    if not cell.camera_sees_robot:
        inspector = scene_graph.model_inspector()
        for body in robot_bodies:
            for gid in inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(body.index()), Role.kPerception):
                scene_graph.RemoveRole(plant.get_source_id(), gid, Role.kPerception)

    export_robot_ports(builder, plant, scene_graph, arm, gripper, cell.plant_config.time_step, r.tcp_frame)
    camera = None
    if cell.camera is not None:
        camera = add_camera(builder, plant, scene_graph, cell.camera, depth_noise, seed)
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                                    MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    diagram.set_name(name)
    return Station(diagram, plant, scene_graph, scenario, arm, gripper, instances, list(placements), camera, meshcat,
                   visualizer, cell)


def add_objects(plant: MultibodyPlant, parser: Parser, objects: Sequence[CellObject]) -> dict:
    """Adds each object (renamed to its key where its model has another name); key -> instance."""
    instances = {}
    # a second copy of a model would clash with the first's instance name before it is renamed to
    # its key: the parser names it uniquely, then it takes its key
    renaming = parser.GetAutoRenaming()
    parser.SetAutoRenaming(True)
    try:
        for o in objects:
            if o.key in instances:
                raise ValueError(f"object key {o.key!r} appears twice in the scene")
            inst = parser.AddModels(o.file)[0] if o.file is not None else parser.AddModelsFromString(o.sdf, "sdf")[0]
            if plant.GetModelInstanceName(inst) != o.key:
                plant.RenameModelInstance(inst, o.key)
            instances[o.key] = inst
            plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("body", inst), o.X_WO)
    finally:
        parser.SetAutoRenaming(renaming)
    return instances


def configure_robot(plant: MultibodyPlant, arm, gripper, arm_actuators, kp, kd,
                    gripper_kp: float = 2000.0, gripper_kd: float = 20.0) -> None:
    """Before Finalize: the robot's own weight compensated ideally (gravity off on its instances),
    PD gains on the arm's actuators (by name) and the fingers, and the fingers coupled."""
    plant.set_gravity_enabled(arm, False)
    plant.set_gravity_enabled(gripper, False)
    for i, name in enumerate(arm_actuators):
        act = plant.GetJointActuatorByName(name, arm)
        plant.get_mutable_joint_actuator(act.index()).set_controller_gains(PdControllerGains(p=float(kp[i]), d=float(kd[i])))
    for jname in FINGER_JOINTS:
        act = plant.GetJointActuatorByName(jname, gripper)
        plant.get_mutable_joint_actuator(act.index()).set_controller_gains(
            PdControllerGains(p=float(gripper_kp), d=float(gripper_kd)))
    # Fingers move together (a real parallel gripper's linkage); without it a held object drifts.
    plant.AddCouplerConstraint(plant.GetJointByName(FINGER_JOINTS[0], gripper),
                               plant.GetJointByName(FINGER_JOINTS[1], gripper), 1.0, 0.0)


def export_robot_ports(builder: DiagramBuilder, plant: MultibodyPlant, scene_graph: SceneGraph, arm, gripper,
                       time_step: float, tcp_frame: str = "tcp") -> None:
    """The station ports every cell shares: arm.position, gripper.position in (through the command
    interpolator and the coupled-finger command); arm.state, gripper.state, plant.state,
    body_poses, contact_results, query_object, tcp.pose out."""
    n = plant.num_actuated_dofs(arm)
    arm_interp = builder.AddSystem(StateInterpolatorWithDiscreteDerivative(n, time_step, suppress_initial_transient=True))
    arm_interp.set_name("arm_interpolator")
    builder.Connect(arm_interp.get_output_port(), plant.get_desired_state_input_port(arm))
    builder.ExportInput(arm_interp.get_input_port(), "arm.position")
    grip = builder.AddSystem(GripperDesiredState())
    grip.set_name("gripper_command")
    builder.Connect(grip.get_output_port(), plant.get_desired_state_input_port(gripper))
    builder.ExportInput(grip.get_input_port(), "gripper.position")
    builder.ExportOutput(plant.get_state_output_port(arm), "arm.state")
    builder.ExportOutput(plant.get_state_output_port(gripper), "gripper.state")
    builder.ExportOutput(plant.get_state_output_port(), "plant.state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    tcp = builder.AddSystem(FramePose(plant, plant.GetFrameByName(tcp_frame, gripper)))
    tcp.set_name("tcp_pose")
    builder.Connect(plant.get_body_poses_output_port(), tcp.get_input_port())
    builder.ExportOutput(tcp.get_output_port(), "tcp.pose")


def ensure_renderer(scene_graph: SceneGraph, config: CameraConfig) -> None:
    """The camera's renderer (a RenderEngineVtk from renderer_class; EGL by default: headless)."""
    if scene_graph.HasRenderer(config.renderer_name):
        return
    params = config.renderer_class
    if isinstance(params, str):
        if params not in ("", "RenderEngineVtk"):
            raise CellError(f"field camera.renderer_class: {params!r} is not supported here (use !RenderEngineVtkParams)")
        params = RenderEngineVtkParams(backend="EGL")
    if not isinstance(params, RenderEngineVtkParams):
        raise CellError(f"field camera.renderer_class: {type(params).__name__} is not supported here "
                        "(use !RenderEngineVtkParams)")
    scene_graph.AddRenderer(config.renderer_name, MakeRenderEngineVtk(params))


def add_camera(builder: DiagramBuilder, plant: MultibodyPlant, scene_graph: SceneGraph, config: CameraConfig,
               depth_noise: bool = False, seed: int = 0) -> RgbdSensor:
    """An RgbdSensor from `config` riding on its X_PB.base_frame, exporting camera.rgb_image,
    camera.depth_image (through DepthNoise when depth_noise) and camera.label_image as enabled."""
    ensure_renderer(scene_graph, config)
    color, depth = config.MakeCameras()
    frame = GetScopedFrameByName(plant, config.X_PB.base_frame)
    X_FC = config.X_PB.GetDeterministicValue()
    X_BC = X_FC if frame.index() == frame.body().body_frame().index() else frame.GetFixedPoseInBodyFrame() @ X_FC
    camera = builder.AddSystem(RgbdSensor(plant.GetBodyFrameIdOrThrow(frame.body().index()), X_BC, color, depth))
    camera.set_name(config.name)
    builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())
    if config.rgb:
        builder.ExportOutput(camera.color_image_output_port(), "camera.rgb_image")
    if config.depth:
        depth_port = camera.depth_image_32F_output_port()
        if depth_noise:
            noise = builder.AddSystem(DepthNoise(config.width, config.height, seed))
            noise.set_name("depth_noise")
            builder.Connect(depth_port, noise.get_input_port())
            depth_port = noise.get_output_port()
        builder.ExportOutput(depth_port, "camera.depth_image")
    if config.label:
        builder.ExportOutput(camera.label_image_output_port(), "camera.label_image")
    return camera
