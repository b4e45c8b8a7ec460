"""The scripted pick: station + differential IK + pick planner + outcome monitor, and a trial runner.

    planner.X_WE_desired -> DifferentialInverseKinematicsIntegrator -> ArmCommandSelector
    planner.q_desired ---------------------------------------------->      |
                                                      station arm.position <+
    planner.gripper_position -> station gripper.position
    station tcp.pose, arm.state -> planner;  phase, body_poses, contact_results -> OutcomeMonitor

`run_pick(...)` builds it for one object, computes the grasp from the object's known geometry,
simulates until the monitor has judged the trial (or the planner is done) and returns a TrialRecord.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantValueSource

from drake_grasp.core import objects
from drake_grasp.core.control import make_diff_ik
from drake_grasp.core.outcome import Outcome, OutcomeMonitor
from drake_grasp.niryo.planner import ArmCommandSelector, Grasp, PickPhase, PickPlanner, judged_phases
from drake_grasp.niryo.geometric import grasp_from_geometry
from drake_grasp.core.scenario import Scenario, scenario_for_object
from drake_grasp.core.station import (
    ARM_LOWER,
    ARM_UPPER,
    ARM_VELOCITY_LIMITS,
    Station,
    make_arm_control_plant,
    make_station,
    set_initial_arm_positions,
)

MAX_TRIAL_SIM_S = 40.0


def add_motion_and_judge(builder: DiagramBuilder, station: Station, planner: PickPlanner, target: str):
    """Adds the planner, differential IK, the arm command selector and the outcome monitor for
    `target`, wired to the station (already in the builder). The planner's "grasp" input is left
    for the caller. Returns (planner, diff_ik, control_plant, monitor)."""
    sd = station.diagram
    scenario = station.scenario
    planner = builder.AddSystem(planner)
    planner.set_name("pick_planner")
    ik, control_plant = make_diff_ik(scenario.plant.time_step, scenario.initial_arm_positions)
    ik.set_name("diff_ik")
    builder.AddSystem(ik)
    selector = builder.AddSystem(ArmCommandSelector())
    selector.set_name("arm_command_selector")
    monitor = builder.AddSystem(
        OutcomeMonitor(station.plant, station.scene_graph, station.object_body(target), station.finger_bodies(),
                       station.plant.GetBodyByName("base", station.gripper), judged_phases())
    )
    monitor.set_name("outcome_monitor")
    builder.Connect(sd.GetOutputPort("tcp.pose"), planner.GetInputPort("tcp.pose"))
    builder.Connect(sd.GetOutputPort("arm.state"), planner.GetInputPort("arm.state"))
    builder.Connect(planner.GetOutputPort("X_WE_desired"), ik.GetInputPort("X_AE_desired"))
    builder.Connect(sd.GetOutputPort("arm.state"), ik.GetInputPort("robot_state"))
    builder.Connect(planner.GetOutputPort("use_robot_state"), ik.GetInputPort("use_robot_state"))
    builder.Connect(ik.get_output_port(), selector.GetInputPort("ik_positions"))
    builder.Connect(planner.GetOutputPort("q_desired"), selector.GetInputPort("joint_positions"))
    builder.Connect(planner.GetOutputPort("arm_mode"), selector.GetInputPort("mode"))
    builder.Connect(selector.get_output_port(), sd.GetInputPort("arm.position"))
    builder.Connect(planner.GetOutputPort("gripper_position"), sd.GetInputPort("gripper.position"))
    builder.Connect(planner.GetOutputPort("phase"), monitor.GetInputPort("phase"))
    builder.Connect(sd.GetOutputPort("body_poses"), monitor.GetInputPort("body_poses"))
    builder.Connect(sd.GetOutputPort("contact_results"), monitor.GetInputPort("contact_results"))
    return planner, ik, control_plant, monitor


def initialize_context(station: Station, diff_ik, context) -> None:
    """Arm at the scenario's initial positions, with the IK integrator and the command
    interpolator starting there too (no start-up jump)."""
    set_initial_arm_positions(station, context)
    q0 = np.asarray(station.scenario.initial_arm_positions, dtype=float)
    diff_ik.SetPositions(diff_ik.GetMyMutableContextFromRoot(context), q0)
    interp = station.diagram.GetSubsystemByName("arm_interpolator")
    interp.set_initial_position(interp.GetMyMutableContextFromRoot(context), q0)


@dataclass
class PickSystem:
    diagram: Diagram
    station: Station
    planner: PickPlanner
    monitor: OutcomeMonitor
    diff_ik: DifferentialInverseKinematicsIntegrator
    target: str
    control_plant: object = None


def build_pick_diagram(
    scenario: Scenario,
    target: str | None = None,
    grasp: Grasp | None = None,
    meshcat: Meshcat | None = None,
) -> PickSystem:
    """The pick diagram for `target` (default: the scenario's first object).

    grasp: the grasp to execute; None computes it from the target's known geometry. The planner's
    "grasp" input is fed by a constant source.
    """
    station = make_station(scenario, meshcat=meshcat)
    target = target or next(iter(station.objects))
    if target not in station.objects:
        raise ValueError(f"target {target!r} is not in the scenario (objects: {list(station.objects)})")
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    planner, ik, control_plant, monitor = add_motion_and_judge(builder, station, PickPlanner(), target)

    if grasp is None:
        placement = station.placements[list(station.objects).index(target)]
        X_WO = RigidTransform(RollPitchYaw(placement.rpy), placement.xyz)
        grasp = grasp_from_geometry(objects.get_object(placement.name), X_WO)
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(grasp)))
    source.set_name("grasp_source")
    builder.Connect(source.get_output_port(), planner.GetInputPort("grasp"))

    builder.ExportOutput(monitor.get_output_port(), "outcome")
    builder.ExportOutput(planner.GetOutputPort("phase"), "phase")
    diagram = builder.Build()
    diagram.set_name("scripted_pick")
    return PickSystem(diagram, station, planner, monitor, ik, target, control_plant)


@dataclass
class TrialRecord:
    object: str
    pose: str
    seed: int
    success: bool
    completed: bool
    failure: str | None
    final_phase: str
    sim_time_s: float
    wall_time_s: float
    lift_height_m: float | None = None
    slip_mm: float | None = None  # object motion in the hand from grasp to the end of the sweep
    slip_deg: float | None = None
    grasp_xyz: list = field(default_factory=list)
    time_step_s: float = 0.0

    def to_json(self) -> str:
        return json.dumps(asdict(self))


def simulate_pick(system: PickSystem, max_sim_s: float = MAX_TRIAL_SIM_S, until_done: bool = True):
    """Runs the pick to its judgement (or the planner's DONE); returns (simulator, context, outcome)."""
    diagram = system.diagram
    context = diagram.CreateDefaultContext()
    initialize_context(system.station, system.diff_ik, context)

    simulator = Simulator(diagram, context)
    outcome_port = diagram.GetOutputPort("outcome")
    phase_port = diagram.GetOutputPort("phase")

    def monitor(root_context):
        outcome: Outcome = outcome_port.Eval(root_context)
        if outcome.failure is not None:
            return EventStatus.ReachedTermination(diagram, f"failed in {outcome.failure}")
        done = int(phase_port.Eval(root_context)[0]) == PickPhase.DONE
        if done or (not until_done and outcome.completed):
            return EventStatus.ReachedTermination(diagram, "finished")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(max_sim_s)
    return simulator, context, outcome_port.Eval(context)


def run_pick(
    name: str,
    pose: int | str = 0,
    seed: int = 0,
    scenario: Scenario | None = None,
    grasp: Grasp | None = None,
    meshcat: Meshcat | None = None,
    record_html: str | Path | None = None,
    time_step: float | None = None,
    until_done: bool = True,
) -> TrialRecord:
    """One pick trial of catalogue object `name` at catalogue pose `pose`, judged by the physics."""
    wall0 = time.perf_counter()
    if scenario is None:
        scenario = scenario_for_object(name, pose, seed)
    if time_step is not None:
        scenario.plant.time_step = time_step
    if record_html and meshcat is None:
        from pydrake.geometry import MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))
    system = build_pick_diagram(scenario, target=name, grasp=grasp, meshcat=meshcat)
    vis = system.station.visualizer
    if record_html and vis is not None:
        vis.StartRecording()
    simulator, context, outcome = simulate_pick(system, until_done=until_done)
    if record_html and vis is not None:
        vis.StopRecording()
        vis.PublishRecording()
        Path(record_html).write_text(meshcat.StaticHtml())
    phase = PickPhase(int(system.diagram.GetOutputPort("phase").Eval(context)[0]))
    placement = system.station.placements[list(system.station.objects).index(system.target)]
    grasp_xyz = []
    src = system.diagram.GetSubsystemByName("grasp_source")
    g = src.get_output_port().Eval(src.GetMyContextFromRoot(context))
    grasp_xyz = [round(float(v), 5) for v in g.X_WG.translation()]
    return TrialRecord(
        object=name,
        pose=placement.pose_name,
        seed=scenario.seed,
        success=bool(outcome.success),
        completed=bool(outcome.completed),
        failure=outcome.failure if outcome.failure else (None if outcome.completed else _unjudged(phase)),
        final_phase=phase.name.lower(),
        sim_time_s=round(context.get_time(), 4),
        wall_time_s=round(time.perf_counter() - wall0, 3),
        lift_height_m=None if outcome.lift_height is None else round(outcome.lift_height, 4),
        slip_mm=None if outcome.slip_mm is None else round(outcome.slip_mm, 3),
        slip_deg=None if outcome.slip_deg is None else round(outcome.slip_deg, 3),
        grasp_xyz=grasp_xyz,
        time_step_s=scenario.plant.time_step,
    )


def _unjudged(phase: PickPhase) -> str:
    """A trial that ran out of time before its checks: the failure is the phase it was stuck in."""
    return f"timeout:{phase.name.lower()}"
