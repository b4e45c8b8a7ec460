"""The pick planner: an explicit state machine that sequences a physically executed pick.

Phases (PickPhase): [MOVE_TO_GDP (joint space, when a grasp detection pose is given)] -> WAIT (for
a grasp; `perceive` is 1 once the arm has settled) -> APPROACH (to the pre-grasp, 5 cm back along
the approach axis) -> DESCEND (to the grasp) -> CLOSE -> LIFT -> STABILITY (joint 6 swept to
-140 deg, then +140 deg, then back, in joint space) -> PLACE (above the place pose) ->
PLACE_DESCEND -> RELEASE -> RETREAT -> HOME (joint space, back to the starting configuration) ->
DONE.

Inputs: grasp (a `Grasp` or None), tcp.pose (measured X_WT), arm.state (12).
Outputs: X_WE_desired (TCP pose for differential IK), arm_mode (0 = pose, 1 = joint),
q_desired (joint-space command, used in arm_mode 1), use_robot_state (for the IK integrator),
gripper_position (per-finger opening, m) and phase (the PickPhase value).
"""

from __future__ import annotations

import copy
import enum
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from drake_grasp.core import assets
from drake_grasp.core.outcome import JudgedPhases
from drake_grasp.core.station import ARM_VELOCITY_LIMITS

PREGRASP_DISTANCE = 0.05  # m back along the approach axis (the source's pre-grasp)
LIFT_HEIGHT = 0.10
STABILITY_RANGE_DEG = (-140.0, 140.0)  # joint 6, the source's stability trajectory
GRIPPER_OPEN = assets.GRIPPER_MAX_Q
GRIPPER_CLOSED = 0.0  # a squeeze target: the actuator's force limit sets the grip force
DEFAULT_PLACE_XY = (0.16, -0.22)


class PickPhase(enum.IntEnum):
    MOVE_TO_GDP = 0
    WAIT = 1
    APPROACH = 2
    DESCEND = 3
    CLOSE = 4
    LIFT = 5
    STABILITY = 6
    PLACE = 7
    PLACE_DESCEND = 8
    RELEASE = 9
    RETREAT = 10
    HOME = 11
    DONE = 12


def judged_phases():
    """The outcome monitor's checks, after the planner's CLOSE, LIFT and STABILITY."""
    return JudgedPhases(initial=PickPhase.MOVE_TO_GDP, start=PickPhase.APPROACH, close=PickPhase.CLOSE,
                        lift=PickPhase.LIFT, stability=PickPhase.STABILITY)


JOINT_PHASES = (PickPhase.MOVE_TO_GDP, PickPhase.STABILITY, PickPhase.HOME)


@dataclass(frozen=True)
class Grasp:
    """A parallel-jaw grasp: TCP pose X_WG (z = approach, y = closing axis) and jaw width (m)."""

    X_WG: RigidTransform
    width: float
    quality: float = 1.0


@dataclass
class PlannerTiming:
    linear_speed: float = 0.15  # m/s, free motion
    slow_speed: float = 0.05  # m/s, final approach and place descent
    lift_speed: float = 0.08
    angular_speed: float = 1.2  # rad/s
    joint6_speed: float = 1.6  # rad/s mean (a smoothstep peaks at 1.875x: below the 3.14 limit)
    settle_s: float = 0.25
    joint_speed_fraction: float = 0.4  # of the velocity limits, for the GDP and home moves
    close_s: float = 0.5
    grip_hold_s: float = 0.4
    lift_hold_s: float = 0.3
    release_s: float = 0.4
    min_segment_s: float = 0.3


def finger_open_q(width: float) -> float:
    """How far each finger opens before closing on a grasp of `width` (m): 2 cm beyond half of it,
    at most the gripper's full stroke."""
    return min(GRIPPER_OPEN, width / 2 + 0.02)


def pregrasp_pose(X_WG: RigidTransform, distance: float = PREGRASP_DISTANCE) -> RigidTransform:
    """The pre-grasp: the grasp pose moved `distance` back along its approach axis (G z)."""
    return X_WG @ RigidTransform([0.0, 0.0, -distance])


def smoothstep(tau: float) -> float:
    """Minimum-jerk time scaling on [0, 1] (zero velocity and acceleration at both ends)."""
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


def interpolate_pose(X0: RigidTransform, X1: RigidTransform, s: float) -> RigidTransform:
    p = (1 - s) * X0.translation() + s * X1.translation()
    q = X0.rotation().ToQuaternion().slerp(s, X1.rotation().ToQuaternion())
    return RigidTransform(RotationMatrix(q), p)


@dataclass
class Segment:
    """One phase's motion: pose (or joint) interpolation from t0 over `move` s, then `hold` s."""

    phase: PickPhase
    t0: float
    move: float
    hold: float = 0.0
    X0: RigidTransform | None = None
    X1: RigidTransform | None = None
    q_knots: list | None = None  # joint phases: [(duration, q_target)], smoothstep between knots
    q0: np.ndarray | None = None
    grip0: float = GRIPPER_OPEN
    grip1: float = GRIPPER_OPEN
    grip_move: float = 0.0

    def __deepcopy__(self, memo):
        # Segments are never mutated once built: contexts may share them (saves a deep copy of
        # every pose per periodic update).
        return self

    @property
    def t_end(self) -> float:
        return self.t0 + self.move + self.hold

    def pose(self, t: float) -> RigidTransform:
        if self.move <= 0:
            return self.X1
        return interpolate_pose(self.X0, self.X1, smoothstep((t - self.t0) / self.move))

    def q(self, t: float) -> np.ndarray:
        q = np.array(self.q0)
        tk = self.t0
        for duration, target in self.q_knots:
            if t <= tk + duration:
                s = smoothstep((t - tk) / duration)
                return (1 - s) * q + s * np.asarray(target)
            q = np.asarray(target, dtype=float)
            tk += duration
        return q

    def grip(self, t: float) -> float:
        if self.grip_move <= 0:
            return self.grip1
        s = min(max((t - self.t0) / self.grip_move, 0.0), 1.0)
        return (1 - s) * self.grip0 + s * self.grip1


@dataclass
class PlannerState:
    """The planner's abstract state; updates replace it (copy.copy), never mutate it in place."""

    segment: Segment
    grasp: Grasp | None = None
    last_pose: RigidTransform = field(default_factory=RigidTransform)
    home_q: np.ndarray | None = None

    def __deepcopy__(self, memo):
        return self


class PickPlanner(LeafSystem):
    """State machine over PickPhase; see the module docstring for ports."""

    def __init__(
        self,
        place_xy=DEFAULT_PLACE_XY,
        timing: PlannerTiming | None = None,
        period: float = 0.01,
        stability_range_deg=STABILITY_RANGE_DEG,
        gdp_q=None,
    ):
        """gdp_q: joint positions of a grasp detection pose to move to first (None: start in WAIT)."""
        super().__init__()
        self._gdp_q = None if gdp_q is None else np.asarray(gdp_q, dtype=float)
        self._timing = timing or PlannerTiming()
        self._place_xy = np.asarray(place_xy, dtype=float)
        self._sweep = [math.radians(a) for a in stability_range_deg]
        self._period = period
        self._grasp_port = self.DeclareAbstractInputPort("grasp", AbstractValue.Make(None))
        self._tcp_port = self.DeclareAbstractInputPort("tcp.pose", AbstractValue.Make(RigidTransform()))
        self._arm_port = self.DeclareVectorInputPort("arm.state", 12)
        init = PlannerState(Segment(PickPhase.WAIT, 0.0, 0.0, X0=RigidTransform(), X1=RigidTransform()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        # Outputs depend on the state and time only (no direct feedthrough), but q_desired, which
        # echoes the measured arm positions outside the joint-space phases.
        st = {self.time_ticket(), self.all_state_ticket()}
        self.DeclareAbstractOutputPort("X_WE_desired", lambda: AbstractValue.Make(RigidTransform()), self._calc_pose,
                                       prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("arm_mode", 1, self._calc_mode, prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("q_desired", 6, self._calc_q)
        self.DeclareAbstractOutputPort("use_robot_state", lambda: AbstractValue.Make(False), self._calc_use_robot_state,
                                       prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("gripper_position", 1, self._calc_grip, prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("phase", 1, self._calc_phase, prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("perceive", 1, self._calc_perceive, prerequisites_of_calc=st)

    # ---- state machine -------------------------------------------------------------------
    def _initialize(self, context, state):
        X = self._tcp_port.Eval(context)
        q = np.asarray(self._arm_port.Eval(context)[:6], dtype=float)
        t = context.get_time()
        if self._gdp_q is not None:
            seg = self._joint_segment(PickPhase.MOVE_TO_GDP, t, q, self._gdp_q, X)
        else:
            seg = Segment(PickPhase.WAIT, t, 0.0, self._timing.settle_s, X0=X, X1=X)
        state.get_mutable_abstract_state(int(self._state)).set_value(PlannerState(seg, None, X, q))

    def _joint_segment(self, phase, t, q0, q1, X) -> Segment:
        tm = self._timing
        move = max(float(np.max(1.875 * np.abs(q1 - q0) / (tm.joint_speed_fraction * ARM_VELOCITY_LIMITS))),
                   tm.min_segment_s)
        return Segment(phase, t, move, tm.settle_s, X0=X, X1=X, q_knots=[(move, np.asarray(q1, float))],
                       q0=np.asarray(q0, float), grip0=GRIPPER_OPEN, grip1=GRIPPER_OPEN)

    def _update(self, context, state):
        ps: PlannerState = copy.copy(context.get_abstract_state(int(self._state)).get_value())
        t = context.get_time()
        seg = ps.segment
        if seg.phase == PickPhase.DONE or t + 1e-9 < seg.t_end:
            return
        if seg.phase == PickPhase.WAIT:
            grasp = self._grasp_port.Eval(context) if self._grasp_port.HasValue(context) else None
            if grasp is None:
                return
            ps.grasp = grasp
        nxt = self._next_segment(ps, t, context)
        ps.segment = nxt
        if nxt.X1 is not None:
            ps.last_pose = nxt.X1
        state.get_mutable_abstract_state(int(self._state)).set_value(ps)

    def _move_time(self, X0: RigidTransform, X1: RigidTransform, speed: float) -> float:
        d = np.linalg.norm(X1.translation() - X0.translation())
        a = (X0.rotation().inverse() @ X1.rotation()).ToAngleAxis().angle()
        # smoothstep peaks at 1.875x the mean speed; keep the peak at `speed`
        return max(1.875 * d / speed, 1.875 * a / self._timing.angular_speed, self._timing.min_segment_s)

    def _pose_segment(self, phase, t, X0, X1, speed, hold=0.0, grip0=None, grip1=None, grip_move=0.0):
        grip1 = grip0 if grip1 is None else grip1
        return Segment(phase, t, self._move_time(X0, X1, speed), hold, X0=X0, X1=X1,
                       grip0=grip0, grip1=grip1, grip_move=grip_move)

    def _next_segment(self, ps: PlannerState, t: float, context) -> Segment:
        tm = self._timing
        seg, g = ps.segment, ps.grasp
        X_prev = ps.last_pose
        open_q = GRIPPER_OPEN if g is None else finger_open_q(g.width)
        P = PickPhase
        if seg.phase == P.MOVE_TO_GDP:
            X = self._tcp_port.Eval(context)  # where the joint move really left the TCP
            ps.last_pose = X
            return Segment(P.WAIT, t, 0.0, tm.settle_s, X0=X, X1=X)
        if seg.phase == P.WAIT:
            return self._pose_segment(P.APPROACH, t, X_prev, pregrasp_pose(g.X_WG), tm.linear_speed,
                                      grip0=seg.grip1, grip1=open_q, grip_move=0.5)
        if seg.phase == P.APPROACH:
            return self._pose_segment(P.DESCEND, t, X_prev, g.X_WG, tm.slow_speed, grip0=open_q)
        if seg.phase == P.DESCEND:
            return Segment(P.CLOSE, t, 0.0, tm.close_s + tm.grip_hold_s, X0=X_prev, X1=X_prev,
                           grip0=open_q, grip1=GRIPPER_CLOSED, grip_move=tm.close_s)
        if seg.phase == P.CLOSE:
            X_lift = RigidTransform(X_prev.rotation(), X_prev.translation() + [0, 0, LIFT_HEIGHT])
            return self._pose_segment(P.LIFT, t, X_prev, X_lift, tm.lift_speed, tm.lift_hold_s, GRIPPER_CLOSED)
        if seg.phase == P.LIFT:
            q0 = np.asarray(self._arm_port.Eval(context)[:6], dtype=float)
            lo, hi = self._sweep
            knots = []
            qa = q0.copy()
            for target6 in (lo, hi, q0[5]):
                qb = qa.copy()
                qb[5] = target6
                knots.append((max(abs(qb[5] - qa[5]) / tm.joint6_speed, tm.min_segment_s), qb))
                qa = qb
            move = sum(k[0] for k in knots)
            return Segment(P.STABILITY, t, move, tm.lift_hold_s, X0=X_prev, X1=X_prev, q_knots=knots, q0=q0,
                           grip0=GRIPPER_CLOSED, grip1=GRIPPER_CLOSED)
        if seg.phase == P.STABILITY:
            above = RigidTransform(X_prev.rotation(), [*self._place_xy, X_prev.translation()[2]])
            return self._pose_segment(P.PLACE, t, X_prev, above, tm.linear_speed, grip0=GRIPPER_CLOSED)
        if seg.phase == P.PLACE:
            down = RigidTransform(X_prev.rotation(), X_prev.translation() - [0, 0, LIFT_HEIGHT - 0.005])
            return self._pose_segment(P.PLACE_DESCEND, t, X_prev, down, tm.slow_speed * 2, grip0=GRIPPER_CLOSED)
        if seg.phase == P.PLACE_DESCEND:
            return Segment(P.RELEASE, t, 0.0, tm.release_s + 0.2, X0=X_prev, X1=X_prev,
                           grip0=GRIPPER_CLOSED, grip1=open_q, grip_move=tm.release_s)
        if seg.phase == P.RELEASE:
            up = RigidTransform(X_prev.rotation(), X_prev.translation() + [0, 0, 0.08])
            return self._pose_segment(P.RETREAT, t, X_prev, up, tm.linear_speed, grip0=open_q)
        if seg.phase == P.RETREAT and ps.home_q is not None:
            q = np.asarray(self._arm_port.Eval(context)[:6], dtype=float)
            return self._joint_segment(P.HOME, t, q, ps.home_q, X_prev)
        return Segment(P.DONE, t, 0.0, 0.0, X0=X_prev, X1=X_prev, grip0=seg.grip1, grip1=seg.grip1)

    # ---- outputs -----------------------------------------------------------------------------
    def _ps(self, context) -> PlannerState:
        return context.get_abstract_state(int(self._state)).get_value()

    def _calc_pose(self, context, output):
        seg = self._ps(context).segment
        if seg.phase in JOINT_PHASES or seg.X0 is None:
            output.set_value(seg.X1 if seg.X1 is not None else RigidTransform())
        else:
            output.set_value(seg.pose(context.get_time()))

    def _calc_mode(self, context, output):
        output.SetAtIndex(0, 1.0 if self._ps(context).segment.phase in JOINT_PHASES else 0.0)

    def _calc_q(self, context, output):
        seg = self._ps(context).segment
        if seg.phase in JOINT_PHASES:
            output.SetFromVector(seg.q(context.get_time()))
        else:
            output.SetFromVector(self._arm_port.Eval(context)[:6])

    def _calc_use_robot_state(self, context, output):
        output.set_value(bool(self._ps(context).segment.phase in JOINT_PHASES))

    def _calc_grip(self, context, output):
        output.SetAtIndex(0, self._ps(context).segment.grip(context.get_time()))

    def _calc_phase(self, context, output):
        output.SetAtIndex(0, float(self._ps(context).segment.phase))

    def _calc_perceive(self, context, output):
        seg = self._ps(context).segment
        output.SetAtIndex(0, 1.0 if seg.phase == PickPhase.WAIT and context.get_time() + 1e-9 >= seg.t_end else 0.0)

    def phase(self, context) -> PickPhase:
        return self._ps(context).segment.phase


class ArmCommandSelector(LeafSystem):
    """Chooses the arm's joint command: differential IK (mode 0) or the planner's joint path (1)."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("ik_positions", 6)
        self.DeclareVectorInputPort("joint_positions", 6)
        self.DeclareVectorInputPort("mode", 1)
        self.DeclareVectorOutputPort("positions", 6, self._calc)

    def _calc(self, context, output):
        joint = self.get_input_port(2).Eval(context)[0] > 0.5
        output.SetFromVector(self.get_input_port(1 if joint else 0).Eval(context))
