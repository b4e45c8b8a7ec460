"""PickPlanner alone, with fixed inputs: phase order, pre-grasp geometry, gripper and joint-6 sweep."""

import math

import numpy as np
from hypothesis import given, settings, strategies as st
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from drake_grasp.niryo.planner import (
    PREGRASP_DISTANCE,
    ArmCommandSelector,
    Grasp,
    PickPhase,
    PickPlanner,
    pregrasp_pose,
)

X_START = RigidTransform(RollPitchYaw(math.pi, 0, 0), [0.22, 0.0, 0.30])
X_GRASP = RigidTransform(RollPitchYaw(math.pi, 0, 0.3), [0.26, 0.02, 0.03])


def run_planner(grasp, t_end=40.0, dt=0.02):
    planner = PickPlanner()
    ctx = planner.CreateDefaultContext()
    planner.GetInputPort("grasp").FixValue(ctx, grasp)
    planner.GetInputPort("tcp.pose").FixValue(ctx, X_START)
    q_arm = np.array([0.1, -0.2, 0.3, 0.0, -1.2, 0.4])
    planner.GetInputPort("arm.state").FixValue(ctx, np.concatenate([q_arm, np.zeros(6)]))
    sim = Simulator(planner, ctx)
    sim.Initialize()
    trace = []
    for t in np.arange(0.0, t_end, dt):
        sim.AdvanceTo(t)
        trace.append(
            (
                t,
                PickPhase(int(planner.GetOutputPort("phase").Eval(ctx)[0])),
                RigidTransform(planner.GetOutputPort("X_WE_desired").Eval(ctx)),  # Eval aliases the cache
                planner.GetOutputPort("gripper_position").Eval(ctx)[0],
                planner.GetOutputPort("q_desired").Eval(ctx).copy(),
                planner.GetOutputPort("arm_mode").Eval(ctx)[0],
            )
        )
    return trace


def test_phase_sequence_is_the_pick_in_order():
    trace = run_planner(Grasp(X_GRASP, 0.05))
    phases = []
    for _, p, *_ in trace:
        if not phases or phases[-1] != p:
            phases.append(p)
    # no GDP to move to: it starts in WAIT
    assert phases == [p for p in PickPhase if p != PickPhase.MOVE_TO_GDP]


def test_without_a_grasp_the_planner_waits():
    trace = run_planner(None, t_end=3.0)
    assert {p for _, p, *_ in trace} == {PickPhase.WAIT}


def test_approach_ends_at_the_pregrasp_and_descent_at_the_grasp():
    trace = run_planner(Grasp(X_GRASP, 0.05))
    last_approach = [X for _, p, X, *_ in trace if p == PickPhase.APPROACH][-1]
    last_descend = [X for _, p, X, *_ in trace if p == PickPhase.DESCEND][-1]
    pre = pregrasp_pose(X_GRASP)
    np.testing.assert_allclose(last_approach.GetAsMatrix4(), pre.GetAsMatrix4(), atol=2e-3)
    np.testing.assert_allclose(last_descend.GetAsMatrix4(), X_GRASP.GetAsMatrix4(), atol=2e-3)


def test_gripper_opens_for_the_width_closes_then_releases():
    trace = run_planner(Grasp(X_GRASP, 0.05))
    grip = {p: [g for _, q, _, g, *_ in trace if q == p] for p in PickPhase}
    assert min(grip[PickPhase.DESCEND]) == max(grip[PickPhase.DESCEND]) == 0.045
    assert grip[PickPhase.CLOSE][-1] == 0.0 and max(grip[PickPhase.LIFT]) == 0.0
    assert grip[PickPhase.RETREAT][-1] == 0.045


def test_stability_phase_sweeps_joint6_over_the_source_range_in_joint_mode():
    trace = run_planner(Grasp(X_GRASP, 0.05), dt=0.01)
    sweep = [(q, mode) for _, p, _, _, q, mode in trace if p == PickPhase.STABILITY]
    q6 = np.array([q[5] for q, _ in sweep])
    assert all(mode == 1.0 for _, mode in sweep)
    assert math.degrees(q6.min()) < -139.0 and math.degrees(q6.max()) > 139.0
    # only joint 6 moves, and it ends where it started
    np.testing.assert_allclose(np.array([q[:5] for q, _ in sweep]), np.tile([0.1, -0.2, 0.3, 0.0, -1.2], (len(sweep), 1)))
    assert abs(q6[-1] - 0.4) < 1e-6
    # the commanded speed respects the Niryo's joint-6 limit (3.14 rad/s)
    assert np.max(np.abs(np.diff(q6))) / 0.01 < 3.14


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3, 3),
    st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(0.0, 0.4),
)
def test_pregrasp_is_exactly_5cm_back_along_the_approach_axis(r, p, y, x0, y0, z0):
    X = RigidTransform(RollPitchYaw(r, p, y), [x0, y0, z0])
    pre = pregrasp_pose(X)
    approach = X.rotation().matrix()[:, 2]
    np.testing.assert_allclose(X.translation() - pre.translation(), PREGRASP_DISTANCE * approach, atol=1e-12)
    np.testing.assert_allclose(pre.rotation().matrix(), X.rotation().matrix(), atol=1e-12)


def test_arm_command_selector_switches_on_mode():
    sel = ArmCommandSelector()
    ctx = sel.CreateDefaultContext()
    sel.GetInputPort("ik_positions").FixValue(ctx, np.ones(6))
    sel.GetInputPort("joint_positions").FixValue(ctx, 2 * np.ones(6))
    sel.GetInputPort("mode").FixValue(ctx, [0.0])
    assert np.all(sel.get_output_port().Eval(ctx) == 1)
    sel.GetInputPort("mode").FixValue(ctx, [1.0])
    assert np.all(sel.get_output_port().Eval(ctx) == 2)
