"""The Niryo One station: the Niryo cell (drake_grasp/core/cells/niryo_one.yaml) built by the core
station builder (core.cell.build_station) for a user's Scenario.

`make_station(scenario)` returns a `Station` whose Diagram exports the ports that core.cell
documents: arm.position (6), gripper.position in; arm.state (12), gripper.state, tcp.pose,
body_poses, contact_results, query_object, plant.state, camera.rgb_image, camera.depth_image,
camera.label_image (when the camera is enabled) out.

What the scenario adds to the cell: its plant: section (Drake's MultibodyPlantConfig), its camera:
section laid over the cell's camera, the workspace square at workspace.center and the ArUco
plates (model directives after the cell's table), then its objects.
"""

from __future__ import annotations

import copy
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydrake.common.schema import Rotation, Transform
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame

from drake_grasp.core import assets
from drake_grasp.core.cell import (  # noqa: F401 - Station, make_parser, configure_robot, export_robot_ports: this module's API since before the builder
    Cell,
    CellObject,
    Station,
    build_station,
    configure_robot,
    export_robot_ports,
    load_cell,
    make_parser,
)
from drake_grasp.core.scenario import Scenario, resolve_placements, validate

SDF_DIR = assets.SDF_DIR
NIRYO_CELL_YAML = Path(__file__).resolve().parent / "cells" / "niryo_one.yaml"


@lru_cache(maxsize=1)
def _niryo_cell() -> Cell:
    return load_cell(NIRYO_CELL_YAML)


def niryo_cell() -> Cell:
    """The Niryo One cell as its YAML describes it (a copy: the caller may change it)."""
    return copy.deepcopy(_niryo_cell())


ARM_JOINTS = tuple(j[0] for j in assets.NIRYO_JOINTS)
ARM_LOWER = np.array([j[5] for j in assets.NIRYO_JOINTS])
ARM_UPPER = np.array([j[6] for j in assets.NIRYO_JOINTS])
ARM_VELOCITY_LIMITS = np.array([j[7] for j in assets.NIRYO_JOINTS])
ARM_KP = np.array(_niryo_cell().robot.arm_kp)
ARM_KD = np.array(_niryo_cell().robot.arm_kd)
GRIPPER_KP = _niryo_cell().robot.gripper_kp
GRIPPER_KD = _niryo_cell().robot.gripper_kd
# The gripper's base frame B is welded to the Niryo tool_link T with B z (approach) = T x (the
# cell's weld; tests/test_station.py checks they agree).
X_TOOL_GRIPPER = RigidTransform(RollPitchYaw(0.0, math.pi / 2, 0.0), [0.0, 0.0, 0.0])
X_GRIPPER_TCP = RigidTransform([0.0, 0.0, assets.GRIPPER_TCP_Z])
X_GRIPPER_CAMERA = RigidTransform(RollPitchYaw(assets.WRIST_CAMERA_RPY), assets.WRIST_CAMERA_XYZ)


def add_arm(plant: MultibodyPlant, parser=None):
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


def marker_pose(marker) -> RigidTransform:
    """X_WM of a scenario MarkerConfig."""
    rpy = [math.radians(a) for a in marker.rpy_deg]
    return RigidTransform(RollPitchYaw(rpy), marker.xyz)


def _weld(parent: str, child: str, translation, rpy_deg=None) -> ModelDirective:
    X = Transform()
    X.translation = [float(v) for v in translation]
    if rpy_deg is not None:  # Drake turns degrees into radians exactly as marker_pose does
        rotation = Rotation()
        rotation.set_rpy_deg([float(a) for a in rpy_deg])
        X.rotation = rotation
    return ModelDirective(add_weld=AddWeld(parent=parent, child=child, X_PC=X))


def scenario_directives(scenario: Scenario) -> list[ModelDirective]:
    """The scenario's fixtures as model directives: the workspace square at workspace.center, then
    one ArUco plate per marker at its pose."""
    out = [ModelDirective(add_model=AddModel(name="workspace", file="package://drake_grasp/workspace.sdf")),
           _weld("world", "workspace::square", [scenario.workspace.center[0], scenario.workspace.center[1], 0.0])]
    for m in scenario.markers:
        name = f"aruco_plate_{m.id}"
        out.append(ModelDirective(add_model=AddModel(name=name, file=f"package://drake_grasp/marker/{name}.sdf")))
        out.append(_weld("world", f"{name}::plate", m.xyz, m.rpy_deg))
    return out


def scenario_cell(scenario: Scenario, cell: Cell | None = None) -> Cell:
    """`cell` (default: the Niryo cell) with the scenario's plant config and camera settings."""
    cell = copy.deepcopy(cell) if cell is not None else niryo_cell()
    cell.plant_config = copy.deepcopy(scenario.plant)
    cell.camera = scenario.camera.to_drake(cell.camera) if scenario.camera.enabled and cell.camera else None
    return cell


def make_station(scenario: Scenario, meshcat: Meshcat | None = None, name: str = "station",
                 cell: Cell | None = None) -> Station:
    """Builds the station Diagram from a validated scenario (see the module doc for its ports), in
    the Niryo cell or another `cell` with the same frames (tool_link, workspace plates)."""
    validate(scenario)
    placements = resolve_placements(scenario)
    objects, seen = [], set()
    for k, pl in enumerate(placements):
        key = f"{pl.name}_{k}" if pl.name in seen else pl.name  # several copies: a unique name each
        seen.add(pl.name)
        objects.append(CellObject(key, RigidTransform(RollPitchYaw(pl.rpy), pl.xyz), file=object_file(pl.name)))
    return build_station(scenario_cell(scenario, cell), objects, extra_directives=scenario_directives(scenario),
                         depth_noise=scenario.camera.depth_noise, seed=scenario.seed, scenario=scenario,
                         placements=placements, meshcat=meshcat, name=name)


def object_file(name: str) -> str:
    """The SDF of an object: sdf/objects/NAME.sdf for the catalogue, the entry's model.sdf for an
    imported object (core.library)."""
    from drake_grasp.core.objects import CATALOGUE, get_object

    if name in CATALOGUE:
        return str(SDF_DIR / "objects" / f"{name}.sdf")
    return get_object(name).sdf_file()


def set_initial_arm_positions(station: Station, root_context, q=None) -> None:
    """Puts the arm (and its commanded position) at q (default: the scenario's initial positions)."""
    q = np.asarray(station.scenario.initial_arm_positions if q is None else q, dtype=float)
    plant_context = station.plant.GetMyMutableContextFromRoot(root_context)
    station.plant.SetPositions(plant_context, station.arm, q)
    station.plant.SetPositions(plant_context, station.gripper, [assets.GRIPPER_MAX_Q] * 2)
