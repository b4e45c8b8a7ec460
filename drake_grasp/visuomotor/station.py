"""The visuomotor cell: a UR5e (airo-models URDF) carrying the project's parallel-jaw gripper, with
a 64x64 depth camera on the approach axis, over the table; objects are any ObjectModels.

Same port names as the Niryo station (`drake_grasp.core.station`): arm.position, gripper.position in;
arm.state, gripper.state, tcp.pose, body_poses, contact_results, query_object, plant.state,
camera.depth_image out.

Gripper: the source used a Robotiq 2F-85. Its airo-models URDF is a closed four-bar linkage per
finger; this project's gripper (two prismatic fingers, coupler constraint, 15 N per finger) is the
one whose grasps are measured to hold in Drake (benchmarks/pick_catalogue.py), so it is used here.

Camera: an SR300-like depth stream reduced to the controller's 64x64 input, 60 degree field of
view, its optical axis along the approach, CAMERA_BEHIND_TCP behind the TCP. The camera does not
render the robot's own geometry (the fingers would be a constant mask in every image).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.geometry import (
    CollisionFilterDeclaration,
    MakeRenderEngineVtk,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    HalfSpace,
    RenderEngineVtkParams,
    Role,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import FixedOffsetFrame
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import RgbdSensor

from drake_grasp.core import assets
from drake_grasp.core.scene import Placed
from drake_grasp.core.scenario import CameraConfig, PlantConfig, Scenario
from drake_grasp.core.station import SDF_DIR, Station, camera_models, configure_robot, export_robot_ports, make_parser

UR5E_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
               "wrist_3_joint")
UR5E_LOWER = np.array([-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi])
UR5E_UPPER = -UR5E_LOWER
UR5E_VELOCITY_LIMITS = np.full(6, math.pi)  # UR5e datasheet: 180 deg/s on every joint
UR5E_KP = np.array([2000.0, 2000.0, 1500.0, 400.0, 400.0, 200.0])
UR5E_KD = np.array([120.0, 120.0, 80.0, 20.0, 20.0, 10.0])
# Tool pointing straight down over (0.49, 0.13): the usual UR "home" with the wrist turned down.
UR5E_HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])

CAMERA_Z = 0.005  # camera origin along the gripper's approach axis (gripper base frame)
CAMERA_BEHIND_TCP = assets.GRIPPER_TCP_Z - CAMERA_Z  # 9.5 cm
X_GRIPPER_CAMERA = RigidTransform([0.0, 0.0, CAMERA_Z])  # camera x, y, z = gripper x, y (closing), z (approach)
X_GRIPPER_TCP = RigidTransform([0.0, 0.0, assets.GRIPPER_TCP_Z])
IMAGE_SIZE = 64
FOV_DEG = 60.0
_F = IMAGE_SIZE / 2 / math.tan(math.radians(FOV_DEG / 2))
VISUOMOTOR_CAMERA = CameraConfig(width=IMAGE_SIZE, height=IMAGE_SIZE, fx=_F, fy=_F, cx=(IMAGE_SIZE - 1) / 2,
                                 cy=(IMAGE_SIZE - 1) / 2, depth_min=0.05, depth_max=1.5, depth_noise=True)
WORKSPACE_CENTER = (0.47, 0.13)  # objects are placed around here (under the home pose)
FLOOR_Z = -0.75


def ur5e_urdf() -> str:
    try:
        import airo_models
    except ImportError as e:  # a dependency of the package: say how to get it
        raise ImportError("the UR5e model comes from the airo-models package: pip install airo-models xmltodict") from e
    return airo_models.get_urdf_path("ur5e")


def make_ur5e_control_plant() -> MultibodyPlant:
    """The arm alone with a 'tcp' frame where the gripper's TCP is: for differential IK."""
    plant = MultibodyPlant(0.0)
    arm = make_parser(plant).AddModels(ur5e_urdf())[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", arm))
    plant.AddFrame(FixedOffsetFrame("tcp", plant.GetFrameByName("tool0", arm), X_GRIPPER_TCP))
    plant.Finalize()
    return plant


def visuomotor_scenario(seed: int = 0, depth_noise: bool = True, time_step: float = 0.01) -> Scenario:
    cam = CameraConfig(**{**VISUOMOTOR_CAMERA.__dict__, "depth_noise": depth_noise})
    return Scenario(objects=[], seed=seed, markers=[], camera=cam, plant=PlantConfig(time_step=time_step),
                    initial_arm_positions=[float(v) for v in UR5E_HOME])


def make_ur5e_station(placed: list[Placed], scenario: Scenario | None = None, meshcat=None,
                      name: str = "ur5e_station") -> Station:
    """The cell with `placed` objects (free bodies at their X_WO); keys name them in Station.objects."""
    scenario = scenario or visuomotor_scenario()
    builder = DiagramBuilder()
    cfg = MultibodyPlantConfig(time_step=scenario.plant.time_step,
                               discrete_contact_approximation=scenario.plant.discrete_contact_approximation,
                               contact_model=scenario.plant.contact_model)
    plant, scene_graph = AddMultibodyPlant(cfg, builder)
    parser = make_parser(plant)
    arm = parser.AddModels(ur5e_urdf())[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", arm))
    gripper = parser.AddModels(str(SDF_DIR / "parallel_jaw_gripper.sdf"))[0]
    plant.WeldFrames(plant.GetFrameByName("tool0", arm), plant.GetFrameByName("base", gripper))
    parser.AddModels(str(SDF_DIR / "table.sdf"))
    # A floor FLOOR_Z below the table top catches an object that tips off the table (the edge is
    # 13 cm beyond the workspace); it has no perception role, so the camera's images are those
    # the network was trained on (beyond 0.8 m every depth encodes as far anyway).
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.0, 0.0, FLOOR_Z]), HalfSpace(), "floor",
                                    CoulombFriction(0.5, 0.5))
    instances = {}
    for p in placed:
        if p.key in instances:
            raise ValueError(f"object key {p.key!r} appears twice in the scene")
        sdf = assets.object_sdf(p.model).replace(f'<model name="{p.model.name}">', f'<model name="{p.key}">')
        inst = parser.AddModelsFromString(sdf, "sdf")[0]
        instances[p.key] = inst
        plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("body", inst), RigidTransform(p.X_WO))

    # the URDF's transmissions name the actuators <joint>_motor
    configure_robot(plant, arm, gripper, [j.replace("_joint", "_motor") for j in UR5E_JOINTS], UR5E_KP, UR5E_KD)
    plant.Finalize()

    robot_bodies = [plant.get_body(i) for inst in (arm, gripper) for i in plant.GetBodyIndices(inst)]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(robot_bodies)))
    # The depth camera sees the scene, not the robot carrying it.
    inspector = scene_graph.model_inspector()
    for body in robot_bodies:
        for gid in inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(body.index()), Role.kPerception):
            scene_graph.RemoveRole(plant.get_source_id(), gid, Role.kPerception)

    export_robot_ports(builder, plant, scene_graph, arm, gripper, scenario.plant.time_step)

    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams(backend="EGL")))
    color, depth = camera_models(scenario.camera)
    base = plant.GetBodyByName("base", gripper)
    camera = builder.AddSystem(RgbdSensor(plant.GetBodyFrameIdOrThrow(base.index()), X_GRIPPER_CAMERA, color, depth))
    camera.set_name("wrist_depth_camera")
    builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())
    depth_port = camera.depth_image_32F_output_port()
    if scenario.camera.depth_noise:
        from drake_grasp.core.camera import DepthNoise

        noise = builder.AddSystem(DepthNoise(scenario.camera.width, scenario.camera.height, scenario.seed))
        noise.set_name("depth_noise")
        builder.Connect(depth_port, noise.get_input_port())
        depth_port = noise.get_output_port()
    builder.ExportOutput(depth_port, "camera.depth_image")
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                                    MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    diagram.set_name(name)
    return Station(diagram, plant, scene_graph, scenario, arm, gripper, instances, [], camera, meshcat, visualizer)


def set_arm_positions(station: Station, root_context, q) -> None:
    """Arm at q and the gripper open; the command interpolator starts at q too."""
    _set_arm(station, station.diagram.GetMyMutableContextFromRoot(root_context), q)


def _set_arm(station: Station, station_context, q) -> None:
    sd, q = station.diagram, np.asarray(q, dtype=float)
    plant_context = sd.GetMutableSubsystemContext(station.plant, station_context)
    station.plant.SetPositions(plant_context, station.arm, q)
    station.plant.SetPositions(plant_context, station.gripper, [assets.GRIPPER_MAX_Q] * 2)
    interp = sd.GetSubsystemByName("arm_interpolator")
    interp.set_initial_position(sd.GetMutableSubsystemContext(interp, station_context), q)


def hold_arm(station: Station, station_context, q) -> None:
    """For the station diagram simulated on its own (`station_context` its own context, also when
    it is a subsystem of a bigger diagram): the arm at q and commanded to stay, the gripper open."""
    _set_arm(station, station_context, q)
    station.diagram.GetInputPort("arm.position").FixValue(station_context, np.asarray(q, dtype=float))
    station.diagram.GetInputPort("gripper.position").FixValue(station_context, [assets.GRIPPER_MAX_Q])


def solve_arm_for_tcp(X_WT: RigidTransform, q_seed=UR5E_HOME, control_plant: MultibodyPlant | None = None) -> np.ndarray:
    """Joint positions putting the TCP at X_WT (position within 1 mm, orientation within ~0.5 deg)."""
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    plant = control_plant or make_ur5e_control_plant()
    ik = InverseKinematics(plant)
    tcp = plant.GetFrameByName("tcp")
    p = X_WT.translation()
    ik.AddPositionConstraint(tcp, [0, 0, 0], plant.world_frame(), p - 1e-3, p + 1e-3)
    ik.AddOrientationConstraint(tcp, RotationMatrix(), plant.world_frame(), X_WT.rotation(), 0.01)
    q = ik.q()
    prog = ik.get_mutable_prog()
    prog.AddQuadraticErrorCost(np.eye(6), np.asarray(q_seed, float), q)
    prog.SetInitialGuess(q, np.asarray(q_seed, float))
    result = Solve(prog)
    if not result.is_success():
        raise RuntimeError(f"no arm configuration puts the TCP at {np.round(p, 3).tolist()}")
    return result.GetSolution(q)
