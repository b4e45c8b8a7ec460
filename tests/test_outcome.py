"""OutcomeMonitor alone, inputs fixed from real plant states: a held object and a dropped one."""

import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from drake_grasp.core.outcome import OutcomeMonitor
from drake_grasp.niryo.planner import PickPhase, judged_phases
from drake_grasp.core.station import make_station, set_initial_arm_positions


@pytest.fixture(scope="module")
def station():
    from drake_grasp.core.scenario import scenario_for_object

    s = scenario_for_object("cube")
    s.camera.enabled = False
    return make_station(s)


def plant_inputs(station, held: bool, lift: float):
    """Body poses and contact results of the plant with the cube held in the pads (or on the table)."""
    ctx = station.diagram.CreateDefaultContext()
    set_initial_arm_positions(station, ctx)
    plant = station.plant
    pc = plant.GetMyMutableContextFromRoot(ctx)
    cube = station.object_body("cube")
    X_start = plant.EvalBodyPoseInWorld(pc, cube)
    if held:
        X_tcp = plant.CalcRelativeTransform(pc, plant.world_frame(), station.tcp_frame())
        plant.SetFreeBodyPose(pc, cube, X_tcp)
        plant.SetPositions(pc, station.gripper, [0.024, 0.024])  # 1 mm into each pad
    else:
        plant.SetFreeBodyPose(pc, cube, RigidTransform(X_start.rotation(), X_start.translation() + [0, 0, lift]))
        plant.SetPositions(pc, station.gripper, [0.0, 0.0])
    # A discrete plant reports the contacts of its last step: take one step from this state.
    station.diagram.GetInputPort("arm.position").FixValue(ctx, station.scenario.initial_arm_positions)
    station.diagram.GetInputPort("gripper.position").FixValue(ctx, [plant.GetPositions(pc, station.gripper)[0]])
    Simulator(station.diagram, ctx).AdvanceTo(station.scenario.plant.time_step)
    poses = [RigidTransform(X) for X in plant.get_body_poses_output_port().Eval(pc)]
    contacts = plant.get_contact_results_output_port().Eval(pc)
    return X_start, poses, contacts


def make_monitor(station):
    m = OutcomeMonitor(
        station.plant, station.scene_graph, station.object_body("cube"), station.finger_bodies(),
        station.plant.GetBodyByName("base", station.gripper), judged_phases(),
    )
    return m, m.CreateDefaultContext()


def step_phases(monitor, ctx, sequence):
    """sequence: (phase, poses, contacts); each held for 0.02 s of monitor updates."""
    sim = Simulator(monitor, ctx)
    t = 0.0
    for phase, poses, contacts in sequence:
        monitor.GetInputPort("phase").FixValue(ctx, [float(phase)])
        monitor.GetInputPort("body_poses").FixValue(ctx, poses)
        monitor.GetInputPort("contact_results").FixValue(ctx, contacts)
        t += 0.02
        sim.AdvanceTo(t)
    return monitor.GetOutputPort("outcome").Eval(ctx)


def test_held_object_is_a_success_and_completes(station):
    X_start, resting, resting_contacts = plant_inputs(station, held=False, lift=0.0)
    _, held, held_contacts = plant_inputs(station, held=True, lift=0.0)
    assert held[int(station.object_body("cube").index())].translation()[2] - X_start.translation()[2] > 0.05
    m, ctx = make_monitor(station)
    out = step_phases(m, ctx, [
        (PickPhase.APPROACH, resting, resting_contacts),
        (PickPhase.CLOSE, held, held_contacts),
        (PickPhase.LIFT, held, held_contacts),
        (PickPhase.STABILITY, held, held_contacts),
        (PickPhase.PLACE, held, held_contacts),
    ])
    assert out.success is True and out.completed is True and out.failure is None
    assert out.contacts_at_close == (True, True)
    assert out.slip_mm == pytest.approx(0.0, abs=1e-9)


def test_dropped_object_fails_the_lift(station):
    _, resting, resting_contacts = plant_inputs(station, held=False, lift=0.0)
    _, held, held_contacts = plant_inputs(station, held=True, lift=0.0)
    m, ctx = make_monitor(station)
    out = step_phases(m, ctx, [
        (PickPhase.APPROACH, resting, resting_contacts),
        (PickPhase.CLOSE, held, held_contacts),
        (PickPhase.LIFT, held, held_contacts),
        (PickPhase.LIFT, resting, resting_contacts),  # it fell back onto the table
        (PickPhase.STABILITY, resting, resting_contacts),
    ])
    assert out.success is False and out.completed is False and out.failure == "lift"


def test_object_dropped_in_the_sweep_fails_completion(station):
    _, resting, resting_contacts = plant_inputs(station, held=False, lift=0.0)
    _, held, held_contacts = plant_inputs(station, held=True, lift=0.0)
    m, ctx = make_monitor(station)
    out = step_phases(m, ctx, [
        (PickPhase.APPROACH, resting, resting_contacts),
        (PickPhase.CLOSE, held, held_contacts),
        (PickPhase.STABILITY, held, held_contacts),
        (PickPhase.PLACE, resting, resting_contacts),
    ])
    assert out.success is True and out.completed is False and out.failure == "stability"


def test_a_lifted_object_not_in_the_fingers_is_no_success(station):
    # 10 cm up but touching nothing: success needs contact with both fingers, not only height
    _, resting, resting_contacts = plant_inputs(station, held=False, lift=0.0)
    _, floating, floating_contacts = plant_inputs(station, held=False, lift=0.10)
    _, held, held_contacts = plant_inputs(station, held=True, lift=0.0)
    m, ctx = make_monitor(station)
    out = step_phases(m, ctx, [
        (PickPhase.APPROACH, resting, resting_contacts),
        (PickPhase.CLOSE, held, held_contacts),
        (PickPhase.LIFT, held, held_contacts),
        (PickPhase.LIFT, floating, floating_contacts),
        (PickPhase.STABILITY, floating, floating_contacts),
    ])
    assert out.success is False and out.failure == "lift"


def test_closing_on_nothing_is_reported_at_close(station):
    _, resting, resting_contacts = plant_inputs(station, held=False, lift=0.0)
    m, ctx = make_monitor(station)
    out = step_phases(m, ctx, [
        (PickPhase.APPROACH, resting, resting_contacts),
        (PickPhase.CLOSE, resting, resting_contacts),
        (PickPhase.LIFT, resting, resting_contacts),
    ])
    assert out.failure == "close" and out.success is False and out.contacts_at_close == (False, False)


def test_several_objects_and_no_close_check(station):
    """Judging several objects (a cluttered scene): any one lifted and held by both fingers is a
    success, `held` names which; without a close check a close on nothing is judged at the lift."""
    from drake_grasp.core.outcome import JudgedPhases

    X_start, resting, resting_contacts = plant_inputs(station, held=False, lift=0.0)
    _, held, held_contacts = plant_inputs(station, held=True, lift=0.0)
    cube = station.object_body("cube")
    base = station.plant.GetBodyByName("base", station.gripper)  # rises with nothing: a second "object"
    phases = JudgedPhases(initial=PickPhase.MOVE_TO_GDP, start=PickPhase.APPROACH, close=None, lift=PickPhase.LIFT)

    def monitor(every_step):
        m = OutcomeMonitor(station.plant, station.scene_graph, [base, cube], station.finger_bodies(), base, phases,
                           period=0.01, every_step=every_step)
        return m, m.CreateDefaultContext()

    # (every_step: the first tick comes at the first step at or after one period: the inputs of the
    # second AdvanceTo)
    for every_step in (False, True):
        m, ctx = monitor(every_step)
        out = step_phases(m, ctx, [
            (PickPhase.APPROACH, resting, resting_contacts),
            (PickPhase.APPROACH, resting, resting_contacts),
            (PickPhase.CLOSE, held, held_contacts),
            (PickPhase.LIFT, held, held_contacts),
            (PickPhase.STABILITY, held, held_contacts),
        ])
        assert out.success is True and out.held == 1 and out.failure is None and out.completed is None
        assert out.contacts_at_close is None  # no close check
        assert out.lifts[0] == (pytest.approx(0.0, abs=1e-3), 0) and out.lifts[1][1] == 2
        assert out.lift_height == pytest.approx(out.lifts[1][0]) and out.lift_height > 0.05
        m, ctx = monitor(every_step)
        out = step_phases(m, ctx, [
            (PickPhase.APPROACH, resting, resting_contacts),
            (PickPhase.APPROACH, resting, resting_contacts),
            (PickPhase.CLOSE, resting, resting_contacts),
            (PickPhase.LIFT, resting, resting_contacts),
            (PickPhase.STABILITY, resting, resting_contacts),
        ])
        assert out.success is False and out.failure == "lift" and out.held is None

