"""The outcome monitor: judges a pick from the simulated physics only.

It reads the planner's phase, the plant's body poses, contact results and finger state, and latches:
- the grasp closed on the object: at the end of CLOSE the object touches both fingers;
- grasp success (definition 2.4): at the end of LIFT the object is >= 5 cm above where it stood
  when the approach began and touches both fingers;
- completion (definition 2.6): at the end of STABILITY it still does.
The first check that fails names the phase in `failure`. Several objects may be judged (a cluttered
scene): success is then any one of them lifted and held by both fingers (`Outcome.held` says which);
the close and stability checks follow the first (the target) and either may be left out.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem

LIFT_SUCCESS_HEIGHT = 0.05


@dataclass(frozen=True)
class JudgedPhases:
    """Which of a planner's phases (its integer `phase` output) the checks follow: the object's
    start height is read on the first tick in `start` or later; each check runs on the first tick
    after its phase ended (phases may be skipped); `stability` None: no completion check. `initial`
    is the phase the planner starts in."""

    initial: int
    start: int
    close: int | None  # None: no close check
    lift: int
    stability: int | None = None


@dataclass
class Outcome:
    success: bool | None = None  # None until judged
    completed: bool | None = None
    failure: str | None = None  # the phase whose check failed: "close", "lift", "stability"
    z_start: float | None = None
    lift_height: float | None = None  # at the success check (m)
    contacts_at_close: tuple[bool, bool] | None = None
    judged_at: float | None = None  # sim time of the last check
    # How far the object moved in the hand between the close check and the stability check.
    slip_mm: float | None = None
    slip_deg: float | None = None
    X_HO_close: RigidTransform | None = None
    # every judged object (in the monitor's order): its height when the approach ended, and at the
    # lift check its rise and how many fingers touch it; `held`: the index of the one held (the last
    # of them if several are)
    z_starts: tuple[float, ...] | None = None
    lifts: tuple[tuple[float, int], ...] | None = None
    held: int | None = None

    def __deepcopy__(self, memo):
        # Updates replace the outcome (copy.copy, then assign); it is never mutated in place.
        return self

    @property
    def finished(self) -> bool:
        return self.failure is not None or self.completed is not None

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("X_HO_close")
        return d


def body_contacts(results: ContactResults, body_of_geometry: dict, body) -> set:
    """Body indices in contact with `body` (point pairs and hydroelastic surfaces)."""
    touching = set()
    b = int(body)
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        a, c = int(info.bodyA_index()), int(info.bodyB_index())
        if a == b:
            touching.add(c)
        elif c == b:
            touching.add(a)
    for i in range(results.num_hydroelastic_contacts()):
        surface = results.hydroelastic_contact_info(i).contact_surface()
        m = body_of_geometry.get(surface.id_M())
        n = body_of_geometry.get(surface.id_N())
        if m == b and n is not None:
            touching.add(n)
        elif n == b and m is not None:
            touching.add(m)
    return touching


class OutcomeMonitor(LeafSystem):
    """Latches an `Outcome` (abstract output "outcome") from phase, poses and contacts.

    `object_body`: the body judged, or a sequence of them (any one lifted and held is a success).
    Ticks: periodic every `period` s; with `every_step`, instead at the start of the first simulator
    step at or after each instant 0 + period + period + ... (accumulated, as a loop of
    `AdvanceTo(t + period)` stops): the state a tick reads is then the one such a loop observed
    there (the events due at that instant not yet handled), so the judgement agrees with it to the
    bit wherever periodic event times and the accumulated instants differ by a rounding."""

    def __init__(self, plant, scene_graph, object_body, finger_bodies, hand_body, phases: JudgedPhases,
                 period: float = 0.01, every_step: bool = False):
        super().__init__()
        inspector = scene_graph.model_inspector()
        self._body_of_geometry = {}
        for gid in inspector.GetAllGeometryIds():
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
            if body is not None:
                self._body_of_geometry[gid] = int(body.index())
        bodies = object_body if isinstance(object_body, (list, tuple)) else [object_body]
        self._objects = tuple(int(b.index()) for b in bodies)
        self._object = self._objects[0]
        self._fingers = tuple(int(b.index()) for b in finger_bodies)
        self._hand = int(hand_body.index())
        self._phases = phases
        self._period = float(period)
        self._phase_port = self.DeclareVectorInputPort("phase", 1)
        self._poses_port = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._contacts_port = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(Outcome()))
        self._last_phase = self.DeclareAbstractState(AbstractValue.Make(int(phases.initial)))
        if every_step:
            self._next_tick = self.DeclareAbstractState(AbstractValue.Make(float(period)))
            self.DeclarePerStepUnrestrictedUpdateEvent(self._step)
        else:
            self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort("outcome", lambda: AbstractValue.Make(Outcome()), self._calc,
                                       prerequisites_of_calc={self.abstract_state_ticket(self._state)})

    def touching_fingers(self, context, body: int | None = None) -> tuple[bool, bool]:
        touching = body_contacts(self._contacts_port.Eval(context), self._body_of_geometry,
                                 self._object if body is None else body)
        return tuple(f in touching for f in self._fingers)

    def object_z(self, context, body: int | None = None) -> float:
        return float(self._poses_port.Eval(context)[self._object if body is None else body].translation()[2])

    def object_heights(self, context) -> tuple[float, ...]:
        poses = self._poses_port.Eval(context)
        return tuple(float(poses[b].translation()[2]) for b in self._objects)

    def judge_lift(self, context, z_starts) -> tuple[int | None, tuple[tuple[float, int], ...]]:
        """(the index of the object held, or None; each object's (rise, fingers touching)): held is
        risen >= LIFT_SUCCESS_HEIGHT above its `z_starts` and touching both fingers (the last such)."""
        held, lifts = None, []
        for k, (b, z0) in enumerate(zip(self._objects, z_starts)):
            rise = self.object_z(context, b) - z0
            fingers = sum(self.touching_fingers(context, b))
            lifts.append((float(rise), int(fingers)))
            if rise >= LIFT_SUCCESS_HEIGHT and fingers == len(self._fingers):
                held = k
        return held, tuple(lifts)

    def X_HO(self, context) -> RigidTransform:
        poses = self._poses_port.Eval(context)
        return poses[self._hand].inverse() @ poses[self._object]

    def _step(self, context, state):
        tick = context.get_abstract_state(int(self._next_tick)).get_value()
        if context.get_time() < tick:
            return
        state.get_mutable_abstract_state(int(self._next_tick)).set_value(tick + self._period)
        self._update(context, state)

    def _update(self, context, state):
        phase = int(self._phase_port.Eval(context)[0])
        last = context.get_abstract_state(int(self._last_phase)).get_value()
        if phase == last:
            return
        out: Outcome = copy.copy(context.get_abstract_state(int(self._state)).get_value())
        t = context.get_time()
        P = self._phases
        if out.z_start is None and phase >= P.start:
            out.z_starts = self.object_heights(context)
            out.z_start = out.z_starts[0]
        if out.failure is None:
            # Each check runs on the first tick after its phase ended (phases may be skipped).
            if P.close is not None and last <= P.close < phase and out.contacts_at_close is None:
                out.contacts_at_close = self.touching_fingers(context)
                out.X_HO_close = self.X_HO(context)
                out.judged_at = t
                if not all(out.contacts_at_close):
                    out.failure, out.success = "close", False
            if out.failure is None and last <= P.lift < phase and out.success is None:
                out.held, out.lifts = self.judge_lift(context, out.z_starts)
                out.lift_height = out.lifts[0 if out.held is None else out.held][0]
                out.success = out.held is not None
                out.judged_at = t
                if not out.success:
                    out.failure = "lift"
            if (out.failure is None and P.stability is not None and last <= P.stability < phase
                    and out.completed is None):
                lifted = self.object_z(context) - out.z_start >= LIFT_SUCCESS_HEIGHT
                out.completed = bool(lifted and all(self.touching_fingers(context)))
                X_rel = out.X_HO_close.inverse() @ self.X_HO(context)
                out.slip_mm = float(np.linalg.norm(X_rel.translation()) * 1000)
                out.slip_deg = float(np.degrees(X_rel.rotation().ToAngleAxis().angle()))
                out.judged_at = t
                if not out.completed:
                    out.failure = "stability"
        if out.failure is not None:
            out.success, out.completed = bool(out.success), bool(out.completed)
        state.get_mutable_abstract_state(int(self._state)).set_value(out)
        state.get_mutable_abstract_state(int(self._last_phase)).set_value(phase)

    def _calc(self, context, output):
        output.set_value(context.get_abstract_state(int(self._state)).get_value())
