"""Choosing the grasp to execute: the first, in rank order, whose pre-grasp and grasp poses both
have an inverse-kinematics solution within the joint limits and without collision of the robot
with the table or the marker plates (Drake's InverseKinematics, SNOPT/IPOPT).

Each grasp is tried as detected and turned half a turn about its approach axis (a parallel jaw is
symmetric), keeping the one that needs the smaller wrist rotation from the current configuration.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import CollisionFilterDeclaration
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.solvers import Solve
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_grasp.core import assets
from drake_grasp.core.station import add_arm, make_parser, marker_pose, SDF_DIR, X_TOOL_GRIPPER
from drake_grasp.niryo.planner import Grasp, pregrasp_pose

POSITION_TOLERANCE = 0.001
ANGLE_TOLERANCE = math.radians(1.0)
MIN_CLEARANCE = 0.002


class GraspIK:
    """IK for the TCP on the arm + gripper, with the table and marker plates as obstacles."""

    def __init__(self, scenario):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        parser = make_parser(plant)
        arm = add_arm(plant, parser)
        gripper = parser.AddModels(str(SDF_DIR / "parallel_jaw_gripper.sdf"))[0]
        plant.WeldFrames(plant.GetFrameByName("tool_link", arm), plant.GetFrameByName("base", gripper), X_TOOL_GRIPPER)
        parser.AddModels(str(SDF_DIR / "table.sdf"))
        for m in scenario.markers:
            plate = parser.AddModels(str(SDF_DIR / "marker" / f"aruco_plate_{m.id}.sdf"))[0]
            plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("plate", plate), marker_pose(m))
        plant.Finalize()
        robot = [plant.get_body(i) for inst in (arm, gripper) for i in plant.GetBodyIndices(inst)]
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(robot)))
        self.diagram = builder.Build()
        self.plant = plant
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self.tcp = plant.GetFrameByName("tcp", gripper)
        self.arm_q = np.array([plant.GetJointByName(j, arm).position_start() for j in
                               ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")])
        self.finger_q = np.array([plant.GetJointByName(j, gripper).position_start() for j in
                                  ("left_finger_slider", "right_finger_slider")])

    def solve(self, X_WG: RigidTransform, q_seed) -> np.ndarray | None:
        """Arm joint positions putting the TCP at X_WG (tolerances 1 mm, 1 deg), or None."""
        ik = InverseKinematics(self.plant, self.plant_context)
        p = X_WG.translation()
        ik.AddPositionConstraint(self.tcp, np.zeros(3), self.plant.world_frame(), p - POSITION_TOLERANCE,
                                 p + POSITION_TOLERANCE)
        ik.AddOrientationConstraint(self.plant.world_frame(), X_WG.rotation(), self.tcp, RotationMatrix(),
                                    ANGLE_TOLERANCE)
        ik.AddMinimumDistanceLowerBoundConstraint(MIN_CLEARANCE, 0.01)
        prog = ik.get_mutable_prog()
        q = ik.q()
        open_q = np.full(2, assets.GRIPPER_MAX_Q)
        prog.AddBoundingBoxConstraint(open_q, open_q, q[self.finger_q])
        guess = np.zeros(self.plant.num_positions())
        guess[self.arm_q] = q_seed
        guess[self.finger_q] = open_q
        prog.SetInitialGuess(q, guess)
        result = Solve(prog)
        if not result.is_success():
            return None
        return result.GetSolution(q)[self.arm_q]


def flipped(g: Grasp) -> Grasp:
    """The same grasp turned half a turn about its approach (G z) axis."""
    return Grasp(g.X_WG @ RigidTransform(RotationMatrix.MakeZRotation(math.pi)), g.width, g.quality)


@dataclass
class Selection:
    ran: bool = False
    grasp: Grasp | None = None
    rank: int | None = None  # 0-based rank of the chosen grasp among the detections
    failure: str | None = None  # "no_grasp_detected" or "no_ik_feasible_grasp"
    tried: int = 0
    ik_ms: float | None = None
    wall_s: tuple | None = None

    def __deepcopy__(self, memo):
        return self


def select_grasp(ik: GraspIK, grasps: list[Grasp], q_seed) -> Selection:
    t0 = time.perf_counter()
    if not grasps:
        return Selection(True, None, None, "no_grasp_detected", 0, 0.0)
    tried = 0
    for rank, g in enumerate(grasps):
        options = []
        for cand in (g, flipped(g)):
            tried += 1
            q_pre = ik.solve(pregrasp_pose(cand.X_WG), q_seed)
            if q_pre is None:
                continue
            q_g = ik.solve(cand.X_WG, q_pre)
            if q_g is None:
                continue
            options.append((abs(q_g[5] - q_seed[5]), cand))
        if options:
            options.sort(key=lambda o: o[0])
            return Selection(True, options[0][1], rank, None, tried, (time.perf_counter() - t0) * 1000)
    return Selection(True, None, None, "no_ik_feasible_grasp", tried, (time.perf_counter() - t0) * 1000)


class GraspSelector(LeafSystem):
    """grasp_poses (ranked Grasp list), arm.state, trigger (the detector's state) -> grasp (the chosen
    Grasp, or None) and selection (a Selection with the failure reason and timing).

    Runs once, on the first tick where the trigger is non-zero (1: grasps detected, -1: none)."""

    def __init__(self, scenario, trigger_period: float = 0.01):
        super().__init__()
        self._ik = GraspIK(scenario)
        self._poses = self.DeclareAbstractInputPort("grasp_poses", AbstractValue.Make([]))
        self._arm = self.DeclareVectorInputPort("arm.state", 12)
        self._trigger = self.DeclareVectorInputPort("trigger", 1)
        self._state = self.DeclareAbstractState(AbstractValue.Make(Selection()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(trigger_period, 0.0, self._update)
        st = {self.all_state_ticket()}
        self.DeclareAbstractOutputPort("grasp", lambda: AbstractValue.Make(None), self._calc_grasp,
                                       prerequisites_of_calc=st)
        self.DeclareAbstractOutputPort("selection", lambda: AbstractValue.Make(Selection()), self._calc_selection,
                                       prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("state", 1, self._calc_state, prerequisites_of_calc=st)

    def _sel(self, context) -> Selection:
        return context.get_abstract_state(int(self._state)).get_value()

    def _update(self, context, state):
        if self._sel(context).ran:
            return
        trig = self._trigger.Eval(context)[0]
        if trig == 0:
            return
        t0 = time.perf_counter()
        grasps = list(self._poses.Eval(context)) if trig > 0 else []
        sel = select_grasp(self._ik, grasps, np.asarray(self._arm.Eval(context)[:6]))
        sel.wall_s = (t0, time.perf_counter())
        state.get_mutable_abstract_state(int(self._state)).set_value(sel)

    def _calc_grasp(self, context, output):
        output.set_value(self._sel(context).grasp)

    def _calc_selection(self, context, output):
        output.set_value(self._sel(context))

    def _calc_state(self, context, output):
        s = self._sel(context)
        output.SetAtIndex(0, 0.0 if not s.ran else (1.0 if s.grasp is not None else -1.0))
