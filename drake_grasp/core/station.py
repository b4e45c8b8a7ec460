"""The Niryo One station: MultibodyPlant + SceneGraph + renderer + wrist RGB-D camera.

`make_station(scenario)` returns a `Station` whose Diagram exports ports with stable names:

inputs
    arm.position         6  commanded joint positions (rad), tracked by the joint PD actuators
    gripper.position     1  commanded finger position (m from the centre line, per finger)
outputs
    arm.state            12 measured joint positions and velocities
    gripper.state        4  finger positions and velocities (left, right)
    tcp.pose             RigidTransform X_WT of the gripper's TCP frame
    body_poses, contact_results, query_object, plant.state
    camera.rgb_image, camera.depth_image, camera.label_image (when the camera is enabled)

The arm's and gripper's own weight is compensated ideally (gravity off on those model instances);
objects feel gravity, so the load of a held object is carried by the PD actuators.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    CollisionFilterDeclaration,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    RenderCameraCore,
    RenderEngineVtkParams,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import FixedOffsetFrame, PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import StateInterpolatorWithDiscreteDerivative
from pydrake.systems.sensors import CameraInfo, RgbdSensor
from pydrake.common.value import AbstractValue

from drake_grasp.core import assets
from drake_grasp.core.scenario import ResolvedPlacement, Scenario, resolve_placements, validate

SDF_DIR = assets.SDF_DIR
ARM_JOINTS = tuple(j[0] for j in assets.NIRYO_JOINTS)
ARM_LOWER = np.array([j[5] for j in assets.NIRYO_JOINTS])
ARM_UPPER = np.array([j[6] for j in assets.NIRYO_JOINTS])
ARM_VELOCITY_LIMITS = np.array([j[7] for j in assets.NIRYO_JOINTS])
ARM_KP = np.array([300.0, 300.0, 200.0, 100.0, 100.0, 50.0])
ARM_KD = np.array([20.0, 20.0, 10.0, 5.0, 3.0, 2.0])
GRIPPER_KP = 2000.0
GRIPPER_KD = 20.0
# The gripper's base frame B is welded to the Niryo tool_link T with B z (approach) = T x.
X_TOOL_GRIPPER = RigidTransform(RollPitchYaw(0.0, math.pi / 2, 0.0), [0.0, 0.0, 0.0])
X_GRIPPER_TCP = RigidTransform([0.0, 0.0, assets.GRIPPER_TCP_Z])
X_GRIPPER_CAMERA = RigidTransform(RollPitchYaw(assets.WRIST_CAMERA_RPY), assets.WRIST_CAMERA_XYZ)


def make_parser(plant: MultibodyPlant) -> Parser:
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(SDF_DIR / "package.xml"))
    return parser


def add_arm(plant: MultibodyPlant, parser: Parser | None = None):
    parser = parser or make_parser(plant)
    return parser.AddModels(str(SDF_DIR / "niryo_one.sdf"))[0]


def make_arm_control_plant() -> MultibodyPlant:
    """The arm alone (6 dof) with a 'tcp' frame where the gripper's TCP is: for differential IK."""
    plant = MultibodyPlant(0.0)
    arm = add_arm(plant)
    tool = plant.GetFrameByName("tool_link", arm)
    plant.AddFrame(FixedOffsetFrame("tcp", tool, X_TOOL_GRIPPER @ X_GRIPPER_TCP))
    plant.Finalize()
    return plant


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
    scenario: Scenario
    arm: object
    gripper: object
    objects: dict  # name -> ModelInstanceIndex
    placements: list[ResolvedPlacement]
    camera: RgbdSensor | None = None
    meshcat: Meshcat | None = None
    visualizer: MeshcatVisualizer | None = None

    def object_body(self, name: str):
        return self.plant.GetBodyByName("body", self.objects[name])

    def finger_bodies(self):
        return (
            self.plant.GetBodyByName("left_finger", self.gripper),
            self.plant.GetBodyByName("right_finger", self.gripper),
        )

    def tcp_frame(self):
        return self.plant.GetFrameByName("tcp", self.gripper)


def camera_models(cfg) -> tuple[ColorRenderCamera, DepthRenderCamera]:
    info = CameraInfo(cfg.width, cfg.height, cfg.fx, cfg.fy, cfg.cx, cfg.cy)
    core = RenderCameraCore("vtk", info, ClippingRange(0.01, 10.0), RigidTransform())
    return ColorRenderCamera(core, False), DepthRenderCamera(core, DepthRange(cfg.depth_min, cfg.depth_max))


def make_station(scenario: Scenario, meshcat: Meshcat | None = None, name: str = "station") -> Station:
    """Builds the station Diagram from a validated scenario (see module doc for its ports)."""
    validate(scenario)
    builder = DiagramBuilder()
    cfg = MultibodyPlantConfig(
        time_step=scenario.plant.time_step,
        discrete_contact_approximation=scenario.plant.discrete_contact_approximation,
        contact_model=scenario.plant.contact_model,
    )
    plant, scene_graph = AddMultibodyPlant(cfg, builder)
    parser = make_parser(plant)
    arm = add_arm(plant, parser)
    gripper = parser.AddModels(str(SDF_DIR / "parallel_jaw_gripper.sdf"))[0]
    plant.WeldFrames(plant.GetFrameByName("tool_link", arm), plant.GetFrameByName("base", gripper), X_TOOL_GRIPPER)
    parser.AddModels(str(SDF_DIR / "table.sdf"))
    ws = parser.AddModels(str(SDF_DIR / "workspace.sdf"))[0]
    plant.WeldFrames(
        plant.world_frame(),
        plant.GetFrameByName("square", ws),
        RigidTransform([scenario.workspace.center[0], scenario.workspace.center[1], 0.0]),
    )
    for m in scenario.markers:
        plate = parser.AddModels(str(SDF_DIR / "marker" / f"aruco_plate_{m.id}.sdf"))[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("plate", plate), marker_pose(m))

    placements = resolve_placements(scenario)
    instances = {}
    for k, pl in enumerate(placements):
        inst = parser.AddModels(str(SDF_DIR / "objects" / f"{pl.name}.sdf"))[0]
        if pl.name in instances:  # several copies: give each a unique model name
            plant.RenameModelInstance(inst, f"{pl.name}_{k}")
            key = f"{pl.name}_{k}"
        else:
            key = pl.name
        instances[key] = inst
        body = plant.GetBodyByName("body", inst)
        plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform(RollPitchYaw(pl.rpy), pl.xyz))

    configure_robot(plant, arm, gripper, ARM_JOINTS, ARM_KP, ARM_KD)
    plant.Finalize()

    # The robot does not collide with itself (arm links and gripper are one rigid chain here).
    robot_bodies = [plant.get_body(i) for inst in (arm, gripper) for i in plant.GetBodyIndices(inst)]
    robot_set = plant.CollectRegisteredGeometries(robot_bodies)
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(robot_set))

    export_robot_ports(builder, plant, scene_graph, arm, gripper, scenario.plant.time_step)

    camera = None
    if scenario.camera.enabled:
        scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams(backend="EGL")))
        color, depth = camera_models(scenario.camera)
        base = plant.GetBodyByName("base", gripper)
        camera = builder.AddSystem(
            RgbdSensor(plant.GetBodyFrameIdOrThrow(base.index()), X_GRIPPER_CAMERA, color, depth)
        )
        camera.set_name("wrist_camera")
        builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())
        builder.ExportOutput(camera.color_image_output_port(), "camera.rgb_image")
        depth_port = camera.depth_image_32F_output_port()
        if scenario.camera.depth_noise:
            from drake_grasp.core.camera import DepthNoise

            noise = builder.AddSystem(DepthNoise(scenario.camera.width, scenario.camera.height, scenario.seed))
            noise.set_name("depth_noise")
            builder.Connect(depth_port, noise.get_input_port())
            depth_port = noise.get_output_port()
        builder.ExportOutput(depth_port, "camera.depth_image")
        builder.ExportOutput(camera.label_image_output_port(), "camera.label_image")

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration)
        )
    diagram = builder.Build()
    diagram.set_name(name)
    station = Station(diagram, plant, scene_graph, scenario, arm, gripper, instances, placements, camera, meshcat, visualizer)
    return station


def configure_robot(plant: MultibodyPlant, arm, gripper, arm_actuators, kp, kd) -> None:
    """Before Finalize: the robot's own weight compensated ideally (gravity off on its instances),
    PD gains on the arm's actuators (by name) and the fingers, and the fingers coupled."""
    plant.set_gravity_enabled(arm, False)
    plant.set_gravity_enabled(gripper, False)
    for i, name in enumerate(arm_actuators):
        act = plant.GetJointActuatorByName(name, arm)
        plant.get_mutable_joint_actuator(act.index()).set_controller_gains(PdControllerGains(p=float(kp[i]), d=float(kd[i])))
    for jname in ("left_finger_slider", "right_finger_slider"):
        act = plant.GetJointActuatorByName(jname, gripper)
        plant.get_mutable_joint_actuator(act.index()).set_controller_gains(PdControllerGains(p=GRIPPER_KP, d=GRIPPER_KD))
    # Fingers move together (a real parallel gripper's linkage); without it a held object drifts.
    plant.AddCouplerConstraint(plant.GetJointByName("left_finger_slider", gripper),
                               plant.GetJointByName("right_finger_slider", gripper), 1.0, 0.0)


def export_robot_ports(builder: DiagramBuilder, plant: MultibodyPlant, scene_graph: SceneGraph, arm, gripper,
                       time_step: float) -> None:
    """The station ports every cell shares: arm.position, gripper.position in (through the command
    interpolator and the coupled-finger command); arm.state, gripper.state, plant.state,
    body_poses, contact_results, query_object, tcp.pose out."""
    arm_interp = builder.AddSystem(StateInterpolatorWithDiscreteDerivative(6, time_step, suppress_initial_transient=True))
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
    tcp = builder.AddSystem(FramePose(plant, plant.GetFrameByName("tcp", gripper)))
    tcp.set_name("tcp_pose")
    builder.Connect(plant.get_body_poses_output_port(), tcp.get_input_port())
    builder.ExportOutput(tcp.get_output_port(), "tcp.pose")


def marker_pose(marker) -> RigidTransform:
    """X_WM of a scenario MarkerConfig."""
    rpy = [math.radians(a) for a in marker.rpy_deg]
    return RigidTransform(RollPitchYaw(rpy), marker.xyz)


def set_initial_arm_positions(station: Station, root_context, q=None) -> None:
    """Puts the arm (and its commanded position) at q (default: the scenario's initial positions)."""
    q = np.asarray(station.scenario.initial_arm_positions if q is None else q, dtype=float)
    plant_context = station.plant.GetMyMutableContextFromRoot(root_context)
    station.plant.SetPositions(plant_context, station.arm, q)
    station.plant.SetPositions(plant_context, station.gripper, [assets.GRIPPER_MAX_Q] * 2)
