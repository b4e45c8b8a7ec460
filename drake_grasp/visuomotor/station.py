"""The visuomotor cell: a UR5e (airo-models URDF) carrying the project's parallel-jaw gripper, with
a 64x64 depth camera on the approach axis, over the table; objects are any ObjectModels. The cell
is drake_grasp/visuomotor/cell.yaml, built by the core station builder (core.cell.build_station).

Same port names as the Niryo station (core.cell documents them): arm.position, gripper.position in;
arm.state, gripper.state, tcp.pose, body_poses, contact_results, query_object, plant.state,
camera.depth_image (the controller's input), camera.rgb_image, camera.label_image out.

Gripper: the source used a Robotiq 2F-85. Its airo-models URDF is a closed four-bar linkage per
finger; this project's gripper (two prismatic fingers, coupler constraint, 15 N per finger) is the
one whose grasps are measured to hold in Drake (benchmarks/pick_catalogue.py), so it is used here.

Camera: an SR300-like depth stream reduced to the controller's 64x64 input, 60 degree field of
view, its optical axis along the approach, CAMERA_BEHIND_TCP behind the TCP. The camera does not
render the robot's own geometry (the fingers would be a constant mask in every image).
"""

from __future__ import annotations

import copy
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.tree import FixedOffsetFrame
from pydrake.solvers import Solve

from drake_grasp.core import assets
from drake_grasp.core.cell import Cell, CellObject, Station, build_station, load_cell, make_parser
from drake_grasp.core.scene import Placed
from drake_grasp.core.scenario import CameraConfig, Scenario
from drake_grasp.core.station import scenario_cell

CELL_YAML = Path(__file__).resolve().parent / "cell.yaml"


@lru_cache(maxsize=1)
def _ur5e_cell() -> Cell:
    return load_cell(CELL_YAML)


def ur5e_cell() -> Cell:
    """The visuomotor cell as its YAML describes it (a copy: the caller may change it)."""
    return copy.deepcopy(_ur5e_cell())


UR5E_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
               "wrist_3_joint")
UR5E_LOWER = np.array([-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi])
UR5E_UPPER = -UR5E_LOWER
UR5E_VELOCITY_LIMITS = np.full(6, math.pi)  # UR5e datasheet: 180 deg/s on every joint
UR5E_KP = np.array(_ur5e_cell().robot.arm_kp)
UR5E_KD = np.array(_ur5e_cell().robot.arm_kd)
# Tool pointing straight down over (0.49, 0.13): the usual UR "home" with the wrist turned down.
UR5E_HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])

X_GRIPPER_CAMERA = _ur5e_cell().camera.X_PB.GetDeterministicValue()  # on the gripper's base, along its approach
CAMERA_Z = float(X_GRIPPER_CAMERA.translation()[2])  # camera origin along the approach axis
CAMERA_BEHIND_TCP = assets.GRIPPER_TCP_Z - CAMERA_Z  # 9.5 cm
X_GRIPPER_TCP = RigidTransform([0.0, 0.0, assets.GRIPPER_TCP_Z])
IMAGE_SIZE = _ur5e_cell().camera.width
FOV_DEG = 60.0
VISUOMOTOR_CAMERA = CameraConfig.from_drake(_ur5e_cell().camera, depth_noise=True)
WORKSPACE_CENTER = (0.47, 0.13)  # objects are placed around here (under the home pose)
FLOOR_Z = _ur5e_cell().floor.z


def ur5e_urdf() -> str:
    """The UR5e URDF's path: the cell's arm directive, resolved through airo_models' folder."""
    cell = _ur5e_cell()
    url = next(d.add_model.file for d in cell.directives if d.add_model is not None and d.add_model.name == cell.robot.arm)
    return make_parser(MultibodyPlant(0.0), cell.python_packages).package_map().ResolveUrl(url)


def make_ur5e_control_plant() -> MultibodyPlant:
    """The arm alone with a 'tcp' frame where the gripper's TCP is: for differential IK."""
    plant = MultibodyPlant(0.0)
    arm = make_parser(plant).AddModels(ur5e_urdf())[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", arm))
    plant.AddFrame(FixedOffsetFrame("tcp", plant.GetFrameByName("tool0", arm), X_GRIPPER_TCP))
    plant.Finalize()
    return plant


@lru_cache(maxsize=1)
def shared_ur5e_control_plant() -> MultibodyPlant:
    """One `make_ur5e_control_plant()` per process, for the trials' IK and differential IK: a
    finalized plant is only read by them (each makes its own Context), so the URDF is parsed once
    rather than once per trial."""
    return make_ur5e_control_plant()


def visuomotor_scenario(seed: int = 0, depth_noise: bool = True, time_step: float = 0.01) -> Scenario:
    """The cell's plant config (with `time_step`) and camera (with or without depth noise)."""
    cell = _ur5e_cell()
    plant = copy.deepcopy(cell.plant_config)
    plant.time_step = time_step
    return Scenario(objects=[], seed=seed, markers=[], camera=CameraConfig.from_drake(cell.camera, depth_noise=depth_noise),
                    plant=plant, initial_arm_positions=[float(v) for v in UR5E_HOME])


def make_ur5e_station(placed: list[Placed], scenario: Scenario | None = None, meshcat=None,
                      name: str = "ur5e_station") -> Station:
    """The cell with `placed` objects (free bodies at their X_WO); keys name them in Station.objects.
    The scenario's plant config and camera settings replace the cell's; its objects, workspace and
    markers are not used."""
    scenario = scenario or visuomotor_scenario()
    objects = [CellObject(p.key, RigidTransform(p.X_WO),
                          sdf=assets.object_sdf(p.model).replace(f'<model name="{p.model.name}">', f'<model name="{p.key}">'))
               for p in placed]
    return build_station(scenario_cell(scenario, _ur5e_cell()), objects, depth_noise=scenario.camera.depth_noise,
                         seed=scenario.seed, scenario=scenario, meshcat=meshcat, name=name)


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
    plant = control_plant or shared_ur5e_control_plant()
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
