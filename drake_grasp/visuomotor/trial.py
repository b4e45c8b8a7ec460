"""The visuomotor experiments: one trial = a scene, a method, the arm really moving the camera,
a physics-judged grasp; campaigns of trials in the same resumable results store as Niryo.

Scenarios (the poster's): single (one object), clutter (5 objects), clutter-moving (5 objects; at a
third of the iterations the object nearest the hand is pushed 3-5 cm and turned up to 30 degrees
on the table: its pose in the plant state is changed, as a person moving it would). Every scene
first settles under physics with the arm held above it (a shape drawn balanced on a tip falls over
then, not during the approach). Motion noise (`MotionNoise`) is an option on any of them. Objects:
the five catalogue objects and the held-out procedural shapes (never in the training data).

A trial is one Diagram (`build_visuomotor_diagram`): station <- differential IK <- controller, the
core OutcomeMonitor judging every object, and the scene's truth (true grasps) for the oracle. It
runs under a Simulator monitor (`_TrialWatch`) that reads the scene when the approach ends and
ends the run once the OutcomeMonitor has judged. A trial's record (`VisuomotorRecord`): success
(physics: after the lift an object is >= 5 cm above where it was and touches both fingers), the
initial and final distance of the hand to the closest true grasp (the final one taken when the
approach ends, against the true grasps of the scene as it is then), iterations run, why the
approach stopped, timing.
"""

from __future__ import annotations

import functools
import math
import time
import traceback
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import ConstantValueSource

from drake_grasp.core.camera import CameraModel
from drake_grasp.core.control import make_diff_ik
from drake_grasp.core.errors import is_divergence as core_is_divergence
from drake_grasp.core.objects import CATALOGUE
from drake_grasp.core.outcome import JudgedPhases, OutcomeMonitor
from drake_grasp.core.paths import DEFAULT_VISUOMOTOR_NETWORKS, MODELS_DIR
from drake_grasp.core.scene import footprint_radius, given_pool, place_objects
from drake_grasp.core.shapes import procedural_shapes, split_shapes
from drake_grasp.core.store import ResultsStore, run_stored_campaign
from drake_grasp.core.weights import models_by_sha256, weights_sha256
from drake_grasp.visuomotor.config import (  # noqa: F401  (SCENARIOS, METHODS re-exported)
    METHODS, NETWORK_METHODS, SCENARIOS, ControllerConfig, MotionNoise, PolicyConfig, VisuomotorConfig,
    campaign_identity,
)
from drake_grasp.visuomotor.controller import Phase, VisuomotorController, generator_of
from drake_grasp.visuomotor.cost import TrueGrasps, cost_to_go, hand_pose_of, true_grasps
from drake_grasp.visuomotor.dataset import hand_rotation
from drake_grasp.visuomotor.policies import build_policy
from drake_grasp.visuomotor.record import (  # noqa: F401  (failure_kind, summarise, CLOSED_Q re-exported)
    CLOSED_Q, VisuomotorRecord, error_record, failure_kind, summarise,
)
from drake_grasp.visuomotor.station import (
    CAMERA_BEHIND_TCP, UR5E_LOWER, UR5E_UPPER, UR5E_VELOCITY_LIMITS, WORKSPACE_CENTER, hold_arm,
    make_ur5e_station, set_arm_positions, shared_ur5e_control_plant, solve_arm_for_tcp, visuomotor_scenario,
)

CLUTTER_OBJECTS = 5
START_CAMERA_HEIGHT = 0.45  # camera above the table at the start
MOVE_DISTANCE = (0.03, 0.05)
MAX_SIM_S = 15.0
# physics before a trial, so that it starts from a scene at rest: at least SETTLE_MIN_S, then until
# every object is still (SETTLE_SPEED m/s, SETTLE_RATE rad/s), at most SETTLE_MAX_S
SETTLE_MIN_S, SETTLE_MAX_S = 1.0, 4.0
SETTLE_SPEED, SETTLE_RATE = 0.005, 0.1
SETTLE_NUDGE_RAD_S, SETTLE_NUDGE_S = 0.6, 0.5  # the nudge, and when every object is stopped again
SCENE_ATTEMPTS = 5  # scenes re-drawn when an object rolls off the table while settling
# a trial whose contact solve diverges (NaN or infinite state, about 1 trial in 400 in clutter: an
# object squeezed by the closing fingers against its neighbours, at the default 10 ms step) is run
# again from its start at this plant time step; the record keeps the first error (`physics_retry`).
# A numerical failure is not a physical outcome; the finer step is the same contact model
RETRY_TIME_STEP = 0.005


@dataclass(frozen=True)
class VisuomotorSpec:
    """One trial: which scene (seed), which method, and the configs it runs with. Plain data: it
    crosses to the worker processes, which build the trial's diagram from it."""

    scenario: str
    method: str
    trial: int
    seed: int
    iterations: int = 75
    motion_noise: bool = False
    # the network methods' cost network (state_dict files; several: combined by policy.ensemble);
    # None: the default pair (paths.DEFAULT_VISUOMOTOR_NETWORKS)
    weights: tuple[str, ...] | None = None
    controller: ControllerConfig = ControllerConfig()
    policy: PolicyConfig = PolicyConfig()
    noise_model: MotionNoise = MotionNoise()
    # the config's objects: the pool scenes are drawn from (trial_pool); empty: the default pool
    object_set: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        return f"{self.scenario}/{self.method}/{'noise' if self.motion_noise else 'clean'}/{self.trial:04d}"

    def as_dict(self) -> dict:
        """The spec as the store holds it (the campaign's config holds the rest)."""
        return {"scenario": self.scenario, "method": self.method, "trial": self.trial, "seed": self.seed,
                "iterations": self.iterations, "motion_noise": self.motion_noise,
                "weights": None if self.weights is None else list(self.weights)}

    def config(self) -> VisuomotorConfig:
        return VisuomotorConfig(scenario=self.scenario, method=self.method, iterations=self.iterations,
                                motion_noise=self.motion_noise, weights=tuple(self.weights or ()),
                                controller=self.controller, policy=self.policy, noise_model=self.noise_model,
                                objects=tuple(self.object_set))

    def validate(self):
        self.config().validate()


def trial_pool(objects=()):
    """key -> ObjectModel of the scenes' objects: the catalogue and the held-out shapes (a new dict of
    the same, immutable, models on every call: made once per process), or the given catalogue names /
    object library entries (placed in their rest poses: the "@1" keys)."""
    if objects:
        return given_pool(objects)
    return dict(_trial_pool())


@functools.lru_cache(maxsize=1)
def _trial_pool():
    _, held = split_shapes(procedural_shapes())
    pool = {f"{m.name}@1": m for m in CATALOGUE.values()}  # "@": placed in their catalogue rest poses
    pool.update({m.name: m for m in held})
    return pool


def trial_scene(spec: VisuomotorSpec, pool=None, attempt: int = 0):
    """(placed objects, start hand (x, y, θ, tcp z), rng) of a trial, all from its seed (and the
    attempt number: a scene whose objects leave the table while settling is drawn again). The
    poses are as drawn, before settling (`build_visuomotor_diagram` settles them). The rng's stream
    goes on in the trial (the policies, the push)."""
    pool = pool or trial_pool(spec.object_set)
    rng = np.random.default_rng([spec.seed, 11] if attempt == 0 else [spec.seed, 11, attempt])
    n = 1 if spec.scenario == "single" else CLUTTER_OBJECTS
    placed = []
    for _ in range(50):  # clutter: retry until all five fit
        placed = place_objects(rng, sorted(pool), n, pool, WORKSPACE_CENTER, 0.03 if n == 1 else 0.09)
        if len(placed) == n:
            break
    if len(placed) != n:
        raise RuntimeError(f"could not place {n} objects without overlap (seed {spec.seed})")
    centre = placed[0].X_WO[:2, 3] if n == 1 else np.asarray(WORKSPACE_CENTER)
    xy = centre + rng.normal(0, 0.02, 2)
    start = np.array([xy[0], xy[1], rng.uniform(-math.pi / 2, math.pi / 2), START_CAMERA_HEIGHT - CAMERA_BEHIND_TCP])
    return placed, start, rng


# ---- the network --------------------------------------------------------------------------------
_MODEL = {}


def weight_paths(weights=None) -> list[str]:
    """The weights files a network campaign names: a file, several, or None (the default pair,
    paths.DEFAULT_VISUOMOTOR_NETWORKS)."""
    if not weights:
        return [str(p) for p in DEFAULT_VISUOMOTOR_NETWORKS]
    return [str(weights)] if isinstance(weights, (str, Path)) else [str(w) for w in weights]


def default_model(weights=None, ensemble: str = PolicyConfig.ensemble):
    """The cost network of `weights` (a file or several; None: the default pair), each file loaded
    once per process; several files give a CostToGoEnsemble combined by `ensemble`."""
    # torch is heavy, and only the network methods need it (plot, gpd and the oracle do not)
    from drake_grasp.visuomotor.costtogo import CostToGoEnsemble, load_model

    paths = weight_paths(weights)
    for p in paths:
        if p not in _MODEL:
            _MODEL[p] = load_model(p)
    return _MODEL[paths[0]] if len(paths) == 1 else CostToGoEnsemble([_MODEL[p] for p in paths], ensemble)


# ---- the trial's diagram ------------------------------------------------------------------------
class SceneTruth(LeafSystem):
    """The true grasps of the scene as the trial knows it (abstract state: those of the settled
    scene, set anew by the scenario's push); output true_grasps (TrueGrasps)."""

    def __init__(self, truth: TrueGrasps):
        super().__init__()
        self._state = self.DeclareAbstractState(AbstractValue.Make(truth))
        self.DeclareAbstractOutputPort("true_grasps", lambda: AbstractValue.Make(TrueGrasps.empty()),
                                       lambda context, out: out.set_value(self.get(context)),
                                       prerequisites_of_calc={self.abstract_state_ticket(self._state)})

    def get(self, context) -> TrueGrasps:
        return context.get_abstract_state(self._state).get_value()

    def set(self, context, truth: TrueGrasps) -> None:
        context.get_mutable_abstract_state(self._state).set_value(truth)


@dataclass
class VisuomotorSystem:
    """A built trial: the diagram and its parts, the scene and the start, and a context ready to
    run (`new_context()` gives another, from the same initial conditions)."""

    spec: VisuomotorSpec
    diagram: object
    context: object
    station: object
    controller: VisuomotorController
    monitor: OutcomeMonitor
    truth: SceneTruth
    diff_ik: object
    placed: list
    start: np.ndarray
    q0: np.ndarray
    scene_attempt: int = 0  # how many drawn scenes had an object roll off the table first
    settle_s: float = 0.0  # physics simulated for the scene to come to rest
    truth_holds: object = None  # holdtruth.HoldChecked: the truth the controller is given is the true grasps that held
    # (a study's option: benchmarks/holds_oracle.py); the record's distances stay to every true grasp

    def new_context(self):
        """A fresh Context of the diagram at the trial's start: the arm at q0, the objects settled;
        the controller, policy, random streams and monitor at their defaults."""
        context = self.diagram.CreateDefaultContext()
        set_arm_positions(self.station, context, self.q0)
        self.diff_ik.SetPositions(self.diff_ik.GetMyMutableContextFromRoot(context), self.q0)
        plant_ctx = self.station.plant.GetMyMutableContextFromRoot(context)
        for p in self.placed:
            self.station.plant.SetFreeBodyPose(plant_ctx, self.station.object_body(p.key), RigidTransform(p.X_WO))
        return context

    @property
    def push_after(self) -> int | None:
        """clutter-moving: the object nearest the hand is pushed at the first observation at which
        the approach has run this many iterations."""
        return self.spec.iterations // 3 if self.spec.scenario == "clutter-moving" else None

    def actual_hand(self, context) -> np.ndarray:
        """The plant's TCP as (x, y, θ)."""
        sd = self.station.diagram
        X = sd.GetOutputPort("tcp.pose").Eval(sd.GetMyContextFromRoot(context))
        return hand_pose_of(X.rotation().matrix(), X.translation())

    def scene_now(self, context) -> list:
        plant = self.station.plant
        plant_ctx = plant.GetMyContextFromRoot(context)
        return [(p.model, plant.EvalBodyPoseInWorld(plant_ctx, self.station.object_body(p.key)).GetAsMatrix4())
                for p in self.placed]

    def gripper_q(self, context) -> float:
        plant = self.station.plant
        return float(plant.GetPositions(plant.GetMyContextFromRoot(context), self.station.gripper)[0])


def build_visuomotor_diagram(spec: VisuomotorSpec, model=None, meshcat=None, pool=None, observe=None,
                             time_step: float | None = None, policy=None, truth_holds=None) -> VisuomotorSystem:
    """station (UR5e + gripper + wrist depth camera + objects) <- differential IK <- controller:

        camera.depth_image -> VisuomotorController.depth_image
        VisuomotorController.X_WE_desired -> DifferentialInverseKinematicsIntegrator -> arm.position
        VisuomotorController.gripper_position -> gripper.position
        tcp.pose, SceneTruth.true_grasps -> VisuomotorController.true_hand, true_grasps
        VisuomotorController.phase, body_poses, contact_results -> OutcomeMonitor

    The arm starts with the camera above the objects (joint positions from IK on the start pose).
    `pool` (key -> ObjectModel): the objects scenes are drawn from (default `trial_pool()`, the
    held-out shapes); `observe(obs)`, if given, sees every Observation the policy is given;
    `time_step`: the plant's (None: the scenario's, 10 ms); `policy`: instead of the spec method's."""
    spec.validate()
    if model is None and spec.method in NETWORK_METHODS and policy is None:
        model = default_model(spec.weights, spec.policy.ensemble)
    control_plant = shared_ur5e_control_plant()
    for attempt in range(SCENE_ATTEMPTS):
        placed, start, rng = trial_scene(spec, pool, attempt=attempt)
        scenario = visuomotor_scenario(seed=spec.seed) if time_step is None else \
            visuomotor_scenario(seed=spec.seed, time_step=time_step)
        station = make_ur5e_station(placed, scenario, meshcat=meshcat)
        q0 = solve_arm_for_tcp(RigidTransform(hand_rotation(start[2]), [start[0], start[1], start[3]]),
                               control_plant=control_plant)
        try:
            placed, settle_s = settle_objects(station, q0, placed, np.random.default_rng([spec.seed, 13, attempt]))
            break
        except SceneLeftTable:
            if attempt == SCENE_ATTEMPTS - 1:
                raise
    builder = DiagramBuilder()
    sd = builder.AddSystem(station.diagram)
    ik, _ = make_diff_ik(station.scenario.plant.time_step, station.scenario.initial_arm_positions, control_plant,
                         UR5E_LOWER, UR5E_UPPER, UR5E_VELOCITY_LIMITS)
    ik.set_name("diff_ik")
    builder.AddSystem(ik)
    truth = builder.AddSystem(SceneTruth(true_grasps([(p.model, p.X_WO) for p in placed], holds=truth_holds)))
    truth.set_name("scene_truth")
    policy = policy or build_policy(spec.method, spec.policy, spec.iterations, model,
                                    CameraModel.from_sensor(station.camera))
    ctrl = builder.AddSystem(VisuomotorController(
        policy, start, spec.controller, spec.iterations, spec.noise_model if spec.motion_noise else None, spec.seed,
        stream=rng.bit_generator.state, observe=observe))
    ctrl.set_name("visuomotor_controller")
    phases = JudgedPhases(initial=Phase.APPROACH, start=Phase.DESCEND, close=None, lift=Phase.LIFT)
    monitor = builder.AddSystem(OutcomeMonitor(
        station.plant, station.scene_graph, [station.object_body(p.key) for p in placed], station.finger_bodies(),
        station.plant.GetBodyByName("base", station.gripper), phases, period=spec.controller.period_s,
        every_step=True))
    monitor.set_name("outcome_monitor")
    builder.Connect(sd.GetOutputPort("camera.depth_image"), ctrl.GetInputPort("depth_image"))
    builder.Connect(sd.GetOutputPort("tcp.pose"), ctrl.GetInputPort("true_hand"))
    builder.Connect(truth.get_output_port(), ctrl.GetInputPort("true_grasps"))
    builder.Connect(ctrl.GetOutputPort("X_WE_desired"), ik.GetInputPort("X_AE_desired"))
    builder.Connect(sd.GetOutputPort("arm.state"), ik.GetInputPort("robot_state"))
    false = builder.AddSystem(ConstantValueSource(AbstractValue.Make(False)))
    builder.Connect(false.get_output_port(), ik.GetInputPort("use_robot_state"))
    builder.Connect(ik.get_output_port(), sd.GetInputPort("arm.position"))
    builder.Connect(ctrl.GetOutputPort("gripper_position"), sd.GetInputPort("gripper.position"))
    builder.Connect(ctrl.GetOutputPort("phase"), monitor.GetInputPort("phase"))
    builder.Connect(sd.GetOutputPort("body_poses"), monitor.GetInputPort("body_poses"))
    builder.Connect(sd.GetOutputPort("contact_results"), monitor.GetInputPort("contact_results"))
    diagram = builder.Build()
    diagram.set_name("visuomotor_trial")
    system = VisuomotorSystem(spec, diagram, None, station, ctrl, monitor, truth, ik, placed, start, q0, attempt,
                              settle_s, truth_holds)
    system.context = system.new_context()
    return system


class SceneLeftTable(RuntimeError):
    pass


def settle_objects(station, q_arm, placed, rng) -> tuple[list, float]:
    """The objects' poses once at rest under physics with the arm held at q_arm (well above
    them; SETTLE_* bound the time): a procedural shape drawn standing on a tip or an end falls over
    here, before the trial, and not under the camera during the approach (then the truth the trial
    is judged against would be stale). Returns (new Placed objects, seconds simulated); raises
    SceneLeftTable if one leaves the table."""
    sd = station.diagram  # simulated alone here, with its own context (it is a subsystem of the trial)
    ctx = sd.CreateDefaultContext()
    hold_arm(station, ctx, q_arm)
    plant_ctx = sd.GetMutableSubsystemContext(station.plant, ctx)
    for p in placed:
        body = station.object_body(p.key)
        station.plant.SetFreeBodyPose(plant_ctx, body, RigidTransform(p.X_WO))
        # a nudge about a horizontal axis: a pose balanced on a tip topples within the settling
        # time instead of standing in its unstable equilibrium for seconds; a stable one rocks back
        w = np.array([*rng.normal(0.0, 1.0, 2), 0.0])
        w *= SETTLE_NUDGE_RAD_S / max(np.linalg.norm(w), 1e-9)
        station.plant.SetFreeBodySpatialVelocity(plant_ctx, body, SpatialVelocity(w, np.zeros(3)))
    sim = Simulator(sd, ctx)
    bodies = [station.object_body(p.key) for p in placed]
    # stopped again after the nudge: an object lying on a round side would otherwise roll away
    # from it; one already toppling from a tip keeps falling under gravity
    sim.AdvanceTo(SETTLE_NUDGE_S)
    for b in bodies:
        station.plant.SetFreeBodySpatialVelocity(plant_ctx, b, SpatialVelocity.Zero())
    while ctx.get_time() < SETTLE_MAX_S:
        sim.AdvanceTo(ctx.get_time() + 0.25)
        if ctx.get_time() < SETTLE_MIN_S:
            continue
        V = [station.plant.EvalBodySpatialVelocityInWorld(plant_ctx, b) for b in bodies]
        if all(np.linalg.norm(v.translational()) < SETTLE_SPEED and np.linalg.norm(v.rotational()) < SETTLE_RATE for v in V):
            break
    out = []
    for p, body in zip(placed, bodies):
        X = station.plant.EvalBodyPoseInWorld(plant_ctx, body).GetAsMatrix4()
        if X[2, 3] < -0.01:
            raise SceneLeftTable(f"object {p.key} fell off the table while the scene settled")
        out.append(replace(p, X_WO=X))
    return out, float(ctx.get_time())


# ---- running a trial ----------------------------------------------------------------------------
@dataclass
class StopSnapshot:
    """The scene when the approach ended (the first observation in the descent)."""

    time: float
    hand: np.ndarray  # the plant's TCP (x, y, θ)
    truth: TrueGrasps  # the true grasps of the scene then
    z0: tuple  # the objects' heights then
    distance: float  # of the hand to the closest of them
    iterations: int
    stop: str
    stop_distance_m: float
    believed_error_m: float


class _TrialWatch:
    """The trial's Simulator monitor. It observes the trial every controller period, at the first
    simulator step ending at or after 0 + period + period + ... (accumulated so, the instants of the
    0.1 s polling loop this replaced: the state it reads is the one that loop read, so the records
    are those of the campaigns run with it). It snapshots the scene when the approach ends and the
    fingers' opening when the lift begins; it stops the simulation for clutter-moving's push
    (`push_due`: the runner pushes, then goes on), and ends the run: at the approach's end
    (approach_only), once the OutcomeMonitor has judged the grasp motion's end (DONE), or at
    MAX_SIM_S."""

    def __init__(self, system: VisuomotorSystem, approach_only: bool):
        self.system, self.approach_only = system, approach_only
        self.period = system.spec.controller.period_s
        self.next_at = 0.0 + self.period
        self.stop: StopSnapshot | None = None
        self.q_closed = None
        self.end_time = self.end_q = None  # the observation that ended the trial
        self.done = False
        self.push_due = None  # the observation time of a push the runner is to make
        self.pushed = False
        self.moved = None  # the push, set by the runner

    @property
    def ended(self) -> bool:
        return self.end_time is not None

    def __call__(self, context):
        s = self.system
        if self.done:  # the grasp motion ended: wait for the OutcomeMonitor's judgement of it
            judged = s.monitor.get_output_port().Eval(s.monitor.GetMyContextFromRoot(context)).success is not None
            return EventStatus.ReachedTermination(s.diagram, "judged") if judged else EventStatus.DidNothing()
        if context.get_time() < self.next_at:
            return EventStatus.DidNothing()
        at, self.next_at = self.next_at, self.next_at + self.period
        st = s.controller.status(s.controller.GetMyContextFromRoot(context))
        if (s.push_after is not None and not self.pushed and st.phase == Phase.APPROACH
                and st.iteration >= s.push_after and at < MAX_SIM_S):
            self.push_due, self.pushed = at, True
            return EventStatus.ReachedTermination(s.diagram, "push")
        if self.stop is None and st.phase >= Phase.DESCEND:
            self.stop = self._snapshot(context, st, at)
            if self.approach_only:
                return self._end(context, at)
        if self.q_closed is None and st.phase >= Phase.LIFT:  # what the fingers closed on, before the lift
            self.q_closed = s.gripper_q(context)
        if st.phase == Phase.DONE:
            self._end(context, at)
            self.done = True
            return EventStatus.DidNothing()
        if at >= MAX_SIM_S:
            return self._end(context, at)
        return EventStatus.DidNothing()

    def _end(self, context, at: float):
        self.end_time, self.end_q = at, self.system.gripper_q(context)
        return EventStatus.ReachedTermination(self.system.diagram, "trial ended")

    def _snapshot(self, context, st, at: float) -> StopSnapshot:
        s = self.system
        hand = s.actual_hand(context)
        # the scene as it is when the approach ends (an object may have been pushed by the fingers
        # or moved by the scenario)
        truth = true_grasps(s.scene_now(context))  # the record's distances: to every true grasp, as always
        mc = s.monitor.GetMyContextFromRoot(context)
        if self.moved is not None:
            plant = s.station.plant
            X_now = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), s.station.object_body(self.moved["object"]))
            X_start = next(p.X_WO for p in s.placed if p.key == self.moved["object"])
            self.moved["displacement_in_plant_m"] = float(np.hypot(*(X_now.translation()[:2] - X_start[:2, 3])))
        return StopSnapshot(at, hand, truth, s.monitor.object_heights(mc), float(cost_to_go(hand[None], truth.poses)[0]),
                            st.iteration, st.stop_reason, st.last_distance,
                            float(np.hypot(*(st.believed[:2] - hand[:2]))))


@dataclass
class TrialRun:
    record: VisuomotorRecord
    stop: StopSnapshot | None


def simulate_trial(system: VisuomotorSystem, context=None, approach_only: bool = False,
                   t_wall: float | None = None) -> TrialRun:
    """Simulates a built trial from `context` (default system.context) to its end; returns its
    record and the scene when the approach ended. `approach_only`: end when the approach does (no
    grasp, success None); `t_wall`: when the trial's wall time began (default: now)."""
    t_wall = time.perf_counter() if t_wall is None else t_wall
    context = context or system.context
    spec, placed = system.spec, system.placed
    init_distance = float(cost_to_go(system.start[None, :3], system.truth.get(system.truth.GetMyContextFromRoot(context)).poses)[0])
    watch = _TrialWatch(system, approach_only)
    sim = Simulator(system.diagram, context)
    sim.set_monitor(watch)
    sim.Initialize()
    t_sim = time.perf_counter()
    sim.AdvanceTo(MAX_SIM_S + 1.0)
    if watch.push_due is not None:  # clutter-moving: the push, between two legs of the simulation
        watch.moved = _move_target(system, context, watch.push_due)
        sim.AdvanceTo(MAX_SIM_S + 1.0)
    sim_wall = time.perf_counter() - t_sim
    mc = system.monitor.GetMyContextFromRoot(context)
    outcome = system.monitor.get_output_port().Eval(mc)
    if outcome.success is not None:
        held, lifts = outcome.held, outcome.lifts
    else:  # not judged (the approach only, or out of time): as the objects are at the end
        z0 = watch.stop.z0 if watch.stop is not None else tuple(p.X_WO[2, 3] for p in placed)
        held, lifts = system.monitor.judge_lift(mc, z0)
    st = system.controller.status(system.controller.GetMyContextFromRoot(context))
    held_key = None if held is None else placed[held].key
    stop = watch.stop
    record = VisuomotorRecord(
        key=spec.key, **spec.as_dict(), objects=[p.key for p in placed],
        success=None if approach_only else held_key is not None, held=held_key,
        lifts={p.key: {"rise_m": rise, "fingers_touching": n} for p, (rise, n) in zip(placed, lifts)},
        gripper_q=watch.end_q if watch.end_q is not None else system.gripper_q(context),
        gripper_q_closed=watch.q_closed,
        failure=("approach_only" if approach_only else None if held_key is not None
                 else "not_finished" if st.phase != Phase.DONE else "not_lifted"),
        init_distance_m=init_distance, final_distance_m=stop.distance if stop else None,
        iterations_run=stop.iterations if stop else st.iteration, stop=stop.stop if stop else "timeout",
        stop_distance_m=stop.stop_distance_m if stop else None,
        believed_error_m=stop.believed_error_m if stop else None,
        true_grasps=len(system.truth.get(system.truth.GetMyContextFromRoot(context))),
        scene_attempt=system.scene_attempt, settle_s=system.settle_s, moved=watch.moved,
        sim_s=float(watch.end_time if watch.end_time is not None else context.get_time()), sim_wall_s=sim_wall,
        wall_s=time.perf_counter() - t_wall)
    return TrialRun(record, stop)


def run_visuomotor_trial(spec: VisuomotorSpec, model=None, meshcat=None, pool=None, observe=None,
                         approach_only: bool = False, time_step: float | None = None) -> VisuomotorRecord:
    """Builds and simulates one trial; returns its record. `pool`, `observe`, `time_step`: as in
    `build_visuomotor_diagram`; `approach_only`: end when the approach does (no grasp, success None)."""
    t_wall = time.perf_counter()
    system = build_visuomotor_diagram(spec, model, meshcat, pool, observe, time_step)
    return simulate_trial(system, approach_only=approach_only, t_wall=t_wall).record


def _move_target(system: VisuomotorSystem, context, at: float) -> dict | None:
    """Pushes the object nearest the hand 3-5 cm across the table (and turns it), clear of the
    others, drawing from the trial's stream in the controller's Context; the scene's truth is then
    that of the moved scene. `at`: the observation's time (recorded)."""
    station, placed = system.station, system.placed
    plant = station.plant
    plant_ctx = plant.GetMyMutableContextFromRoot(context)
    ctrl_ctx = system.controller.GetMyMutableContextFromRoot(context)
    rng = generator_of(ctrl_ctx.get_abstract_state(system.controller.stream_index).get_value())
    hand = system.actual_hand(context)
    poses = {p.key: plant.EvalBodyPoseInWorld(plant_ctx, station.object_body(p.key)) for p in placed}
    target = min(placed, key=lambda p: np.hypot(*(poses[p.key].translation()[:2] - hand[:2])))
    X = poses[target.key]
    r = footprint_radius(target.model, X.GetAsMatrix4())
    moved = None
    for _ in range(30):
        ang = rng.uniform(-math.pi, math.pi)
        dist = rng.uniform(*MOVE_DISTANCE)
        xy = X.translation()[:2] + dist * np.array([math.cos(ang), math.sin(ang)])
        if all(np.hypot(*(xy - poses[p.key].translation()[:2])) > r + footprint_radius(p.model, poses[p.key].GetAsMatrix4()) + 0.004
               for p in placed if p.key != target.key):
            yaw = rng.uniform(-math.radians(30), math.radians(30))
            R = RotationMatrix.MakeZRotation(yaw) @ X.rotation()
            plant.SetFreeBodyPose(plant_ctx, station.object_body(target.key),
                                  RigidTransform(R, [xy[0], xy[1], X.translation()[2]]))
            plant.SetFreeBodySpatialVelocity(plant_ctx, station.object_body(target.key), SpatialVelocity.Zero())
            moved = {"object": target.key, "distance_m": float(dist), "yaw_deg": math.degrees(yaw),
                     "at_s": float(at)}
            break
    ctrl_ctx.get_mutable_abstract_state(system.controller.stream_index).set_value(rng.bit_generator.state)
    system.truth.set(system.truth.GetMyMutableContextFromRoot(context),
                     true_grasps(system.scene_now(context), holds=system.truth_holds))
    return moved


def is_divergence(error: BaseException) -> bool:
    """Whether an exception of a trial is the contact solve diverging (core.errors.is_divergence:
    SAP not converging, Drake's NaN checks), not a bug. The project's own errors (weights, store, a
    scene off the table) are not."""
    return not isinstance(error, SceneLeftTable) and core_is_divergence(error)


def run_trial_record(spec: VisuomotorSpec, run=None) -> dict:
    """A trial's stored record, whatever happens: a diverged contact solve is run again once at
    RETRY_TIME_STEP (the record's `physics_retry` says so and keeps the first error); any other
    exception, or a second failure, becomes an error record (a bug, not an outcome: kept visible in
    the results). `run(spec, time_step) -> record dict`: the trial (default `run_visuomotor_trial`)."""
    run = run or (lambda s, time_step: run_visuomotor_trial(s, time_step=time_step).to_dict())

    def failed(e):
        return error_record(spec.as_dict(), spec.key, e, traceback.format_exc(limit=5))

    try:
        return run(spec, None)
    except Exception as e:
        if not is_divergence(e):
            return failed(e)
        retry = {"time_step": RETRY_TIME_STEP, "first_error": failed(e)["failure"][:500]}
    try:
        rec = run(spec, RETRY_TIME_STEP)
    except Exception as e:
        rec = failed(e)
    rec["physics_retry"] = retry
    return rec


# ---- campaigns ----------------------------------------------------------------------------------
def trial_seed(seed: int, scenario: str, trial: int) -> int:
    # The same scenes for every method and noise setting: methods are compared on equal ground.
    return zlib.crc32(f"{seed}:{scenario}:{trial}".encode())


def specs_of(config: VisuomotorConfig) -> list[VisuomotorSpec]:
    """The trials of a campaign config."""
    config.validate()
    weights = tuple(weight_paths(config.weights)) if config.weights else None
    return [VisuomotorSpec(config.scenario, config.method, t, trial_seed(config.seed, config.scenario, t),
                           config.iterations, config.motion_noise, weights, config.controller, config.policy,
                           config.noise_model, tuple(config.objects))
            for t in range(config.trials)]


def visuomotor_specs(scenario: str, method: str, trials: int, seed: int = 0, iterations: int = 75,
                     motion_noise: bool = False, weights=None, config: VisuomotorConfig | None = None
                     ) -> list[VisuomotorSpec]:
    """The trials of `config` (default: the default config) with these fields set. `weights`
    (network methods only: a file or several, combined by policy.ensemble; None: the config's, else
    the default pair) is recorded in each spec, and its SHA-256 in the campaign's config."""
    base = config or VisuomotorConfig()
    w = base.weights if weights is None else tuple(weight_paths(weights))
    return specs_of(replace(base, scenario=scenario, method=method, trials=trials, seed=seed, iterations=iterations,
                            motion_noise=motion_noise, weights=w))


def trial_seed_of(specs) -> int | None:
    first = [s for s in specs if s.trial == 0]
    return first[0].seed if first else None


def campaign_name(scenario: str, method: str, motion_noise: bool) -> str:
    return f"visuomotor/{scenario}/{method}/{'noise' if motion_noise else 'clean'}"


def campaign_config(specs: list[VisuomotorSpec], weights=None) -> dict:
    """A campaign's identity (`config.campaign_identity`): its config serialised, the weights'
    SHA-256s (those of `weights`, default the specs'), the code versions. Resuming with another is
    refused."""
    s0 = specs[0]
    shas = None
    if s0.method in NETWORK_METHODS:
        shas = [weights_sha256(p) for p in weight_paths(weights if weights is not None else s0.weights)]
    return campaign_identity(s0.config(), trial_seed_of(specs), shas)


def _run_spec(spec: VisuomotorSpec):
    # torch only in the workers that run trials: one thread each (the pool is the parallelism)
    import torch

    torch.set_num_threads(1)
    return spec.as_dict(), run_trial_record(spec)


def run_campaign(specs: list[VisuomotorSpec], out_dir, workers: int = 2, resume: bool = False,
                 progress: bool = True, retry_errors: bool = False, reuse=(), executor: str = "local",
                 address: str | None = None) -> list[dict]:
    """retry_errors (with resume): stored error trials are run again (as `run_trial_record` would
    now: trials stored before RETRY_TIME_STEP existed kept the divergence as an error).
    reuse: results folders whose trials of the same campaign and config are copied rather than run.
    executor "ray": Ray tasks on the cluster at `address`; each node first checks the network's
    weights files against the config's weights_sha256."""
    s0 = specs[0]
    config = campaign_config(specs)
    shas = config.get("weights_sha256")
    expected = list(zip(weight_paths(s0.weights), shas)) if shas else ()
    return run_stored_campaign(out_dir, campaign_name(s0.scenario, s0.method, s0.motion_noise),
                               config, specs, _run_spec, workers, resume, progress,
                               retry_errors=retry_errors, reuse=reuse, executor=executor, address=address,
                               expected_weights=expected)


def stored_identity_weights(config: dict) -> list[str] | None:
    """The weights SHA-256s a stored campaign config records (either form); None without a network."""
    shas = config.get("weights_sha256", (config.get("network") or {}).get("weights_sha256"))
    if shas is None:
        return None
    return [shas] if isinstance(shas, str) else list(shas)


def stored_campaign_weights(store_dir, campaign: str) -> list[str] | None:
    """The weights files in models/ that drove campaign `campaign` of the results folder
    `store_dir`, found by the SHA-256s its config records (in that order); None for a campaign of
    a method without a network. Raises ValueError naming the folder, the campaign and the SHA-256s
    no file in models/ has (pass the files themselves then)."""
    path = Path(store_dir) / "results.sqlite"
    if not path.is_file():
        raise ValueError(f"{path}: no results database")
    store = ResultsStore(path)
    try:
        config = store.config(campaign)
    finally:
        store.close()
    if config is None:
        raise ValueError(f"{path}: no campaign {campaign!r}")
    shas = stored_identity_weights(config)
    if shas is None:
        return None
    by_sha = models_by_sha256()
    missing = [h for h in shas if h not in by_sha]
    if missing:
        raise ValueError(f"{path}: campaign {campaign!r} was driven by weights of SHA-256 {', '.join(missing)}, "
                         f"which no file in {MODELS_DIR} has: pass them with --weights")
    return [str(by_sha[h]) for h in shas]
