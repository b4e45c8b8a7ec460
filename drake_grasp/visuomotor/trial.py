"""The visuomotor experiments: one trial = a scene, a method, the arm really moving the camera,
a physics-judged grasp; campaigns of trials in the same resumable results store as Niryo.

Scenarios (the poster's): single (one object), clutter (5 objects), clutter-moving (5 objects; at a
third of the iterations the object nearest the hand is pushed 3-5 cm and turned up to 30 degrees
on the table: its pose in the plant state is changed, as a person moving it would). Every scene
first settles under physics with the arm held above it (a shape drawn balanced on a tip
falls over then, not during the approach). Motion noise
(`MotionNoise`) is an option on any of them. Objects: the five catalogue objects and the held-out
procedural shapes (never in the training data), drawn at random.

A trial's record: success (physics: after the lift an object is >= 5 cm above where it was and
touches both fingers), the initial and final distance of the hand to the closest true grasp (the
final one taken when the approach ends, against the true grasps of the scene as it is then),
iterations run, why the approach stopped, timing. Heights are measured against where each object
is when the approach ends (after anything settled or was moved).
"""

from __future__ import annotations

import math
import time
import traceback
import zlib
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from drake_grasp.core.weights import weights_sha256  # noqa: F401  (re-exported)
from drake_grasp.core.outcome import LIFT_SUCCESS_HEIGHT, body_contacts
from drake_grasp.visuomotor.controller import CONTROLLER_VERSION

SCENARIOS = ("single", "clutter", "clutter-moving")
METHODS = ("ctr", "reg", "reg+ctr", "gpd", "oracle")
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
_DIVERGENCE_MARKS = ("NaN", "non-finite")
SCENE_VERSION = 2  # 2: scenes settle before the trial; recorded in each campaign's config


@dataclass(frozen=True)
class VisuomotorSpec:
    scenario: str
    method: str
    trial: int
    seed: int
    iterations: int = 75
    motion_noise: bool = False
    # the network methods' cost network (state_dict files; several: combined by control.visuomotor.ENSEMBLE);
    # None: the default pair (paths.DEFAULT_VISUOMOTOR_NETWORKS)
    weights: tuple[str, ...] | None = None

    @property
    def key(self) -> str:
        return f"{self.scenario}/{self.method}/{'noise' if self.motion_noise else 'clean'}/{self.trial:04d}"

    def validate(self):
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario {self.scenario!r}: choose one of {', '.join(SCENARIOS)}")
        if self.method not in METHODS:
            raise ValueError(f"method {self.method!r}: choose one of {', '.join(METHODS)}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, not {self.iterations}")
        if self.weights is not None:
            if self.method not in NETWORK_METHODS:
                raise ValueError(f"weights are for the network methods ({', '.join(NETWORK_METHODS)}), "
                                 f"not {self.method!r}")
            for w in self.weights:
                if not Path(w).is_file():
                    raise ValueError(f"weights file not found: {w}")


def trial_pool():
    from drake_grasp.core.objects import CATALOGUE
    from drake_grasp.core.shapes import procedural_shapes, split_shapes

    _, held = split_shapes(procedural_shapes())
    pool = {f"{m.name}@1": m for m in CATALOGUE.values()}  # "@": placed in their catalogue rest poses
    pool.update({m.name: m for m in held})
    return pool


def trial_scene(spec: VisuomotorSpec, pool=None, attempt: int = 0):
    """(placed objects, start hand (x, y, θ, tcp z), rng) of a trial, all from its seed (and the
    attempt number: a scene whose objects leave the table while settling is drawn again). The
    poses are as drawn, before settling (`build_visuomotor_diagram` settles them)."""
    from drake_grasp.core.scene import place_objects
    from drake_grasp.visuomotor.station import CAMERA_BEHIND_TCP, WORKSPACE_CENTER

    pool = pool or trial_pool()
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


def _scene_now(station, context, placed):
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    return [(p.model, station.plant.EvalBodyPoseInWorld(plant_ctx, station.object_body(p.key)).GetAsMatrix4())
            for p in placed]


def _actual_hand(station, context) -> np.ndarray:
    from drake_grasp.visuomotor.cost import hand_pose_of

    X = station.diagram.GetOutputPort("tcp.pose").Eval(station.diagram.GetMyContextFromRoot(context))
    return hand_pose_of(X.rotation().matrix(), X.translation())


def build_policy(spec: VisuomotorSpec, model, rng, station=None, context_ref=None, truth_ref=None):
    from drake_grasp.visuomotor import controller as vm

    if spec.method == "ctr":
        return vm.NetworkPolicy(model, rng)
    if spec.method == "reg":
        return vm.OneShotPolicy(vm.network_one_shot(model, rng))
    if spec.method == "reg+ctr":
        return vm.SwitchPolicy(vm.OneShotPolicy(vm.network_one_shot(model, rng)), vm.NetworkPolicy(model, rng),
                               spec.iterations // 2)
    if spec.method == "gpd":
        return vm.OneShotPolicy(gpd_choose(station, rng))
    if spec.method == "oracle":
        return vm.OraclePolicy(lambda: truth_ref[0].poses, lambda: _actual_hand(station, context_ref[0]), rng)
    raise ValueError(spec.method)


def gpd_choose(station, rng):
    from drake_grasp.visuomotor.dataset import hand_camera_pose
    from drake_grasp.core.pointcloud import depth_to_world, detect_top_grasps
    from drake_grasp.core.camera import CameraModel

    camera = CameraModel.from_sensor(station.camera)

    def choose(depth, believed):
        pts = depth_to_world(depth, camera, hand_camera_pose(believed[:3], believed[3]))
        found = detect_top_grasps(pts, rng)
        return found[0][0] if found else np.array(believed[:3])

    return choose


_MODEL = {}
NETWORK_METHODS = ("ctr", "reg", "reg+ctr")
# 2: ctr (and the oracle) commit to a goal (switch margin, no switch near the stop) and every
# network method averages the prediction over the image's symmetric views
# (`CostToGoNet.predict(symmetric=True)`)
# 3: and they pay TURN_COST for turning (version 2 chased a yaw preferred relative to the view)
NETWORK_POLICY_VERSION = 3  # and the campaign config records VIEW_SPREAD (and VETO_COST if not 0) beside it


def weight_paths(weights=None) -> list[str]:
    """The weights files a network campaign names: a file, several, or None (the default pair,
    paths.DEFAULT_VISUOMOTOR_NETWORKS: models/costtogo.pt and models/costtogo_m2h2.pt)."""
    from drake_grasp.core.paths import DEFAULT_VISUOMOTOR_NETWORKS

    if not weights:
        return [str(p) for p in DEFAULT_VISUOMOTOR_NETWORKS]
    return [str(weights)] if isinstance(weights, (str, Path)) else [str(w) for w in weights]


def network_identity(path=None) -> dict:
    """What a network campaign's results depend on beyond the scenes: the weights (SHA-256 of the
    state_dict file) and the version of the policies that use them."""
    from drake_grasp.visuomotor.controller import ENSEMBLE, STOP_CHECKS, STOP_VETO, VETO_COST, VIEW_SPREAD

    shas = [weights_sha256(p) for p in weight_paths(path)]
    # one file: its SHA-256 (as campaigns before ensembles); several: the list
    identity = {"weights_sha256": shas[0] if len(shas) == 1 else shas, "policy_version": NETWORK_POLICY_VERSION,
                "view_spread": VIEW_SPREAD}
    if len(shas) > 1 and ENSEMBLE != "mean":  # how several networks combine (campaigns before: the mean)
        identity["ensemble"] = ENSEMBLE
    if VETO_COST:  # the geometric veto, off by default (campaigns before it carry no such key)
        identity["veto_cost"] = VETO_COST
    if STOP_CHECKS:  # the stop check, off by default (likewise)
        identity["stop_checks"], identity["stop_veto"] = STOP_CHECKS, STOP_VETO
    return identity


def stored_campaign_weights(store_dir, campaign: str) -> list[str] | None:
    """The weights files in models/ that drove campaign `campaign` of the results folder
    `store_dir`, found by the SHA-256s its config records (in that order); None for a campaign of
    a method without a network. Raises ValueError naming the folder, the campaign and the SHA-256s
    no file in models/ has (pass the files themselves then)."""
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.core.paths import MODELS_DIR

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
    if "network" not in config:
        return None
    shas = config["network"]["weights_sha256"]
    shas = [shas] if isinstance(shas, str) else list(shas)
    by_sha = {weights_sha256(f): f for f in sorted(MODELS_DIR.glob("*.pt"))}
    missing = [h for h in shas if h not in by_sha]
    if missing:
        raise ValueError(f"{path}: campaign {campaign!r} was driven by weights of SHA-256 {', '.join(missing)}, "
                         f"which no file in {MODELS_DIR} has: pass them with --weights")
    return [str(by_sha[h]) for h in shas]


def default_model(weights=None):
    """The cost network of `weights` (a file or several; None: the default pair), loaded once per
    process; several files give a CostToGoEnsemble (combined by control.visuomotor.ENSEMBLE)."""
    from drake_grasp.visuomotor.costtogo import CostToGoEnsemble, load_model

    paths = weight_paths(weights)
    for p in paths:
        if p not in _MODEL:
            _MODEL[p] = load_model(p)
    from drake_grasp.visuomotor.controller import ENSEMBLE

    return _MODEL[paths[0]] if len(paths) == 1 else CostToGoEnsemble([_MODEL[p] for p in paths], ENSEMBLE)


@dataclass
class VisuomotorSystem:
    """A built trial: the diagram and its parts, the scene and the start, and a context ready to run."""

    diagram: object
    context: object
    station: object
    controller: object
    diff_ik: object
    placed: list
    start: np.ndarray
    rng: np.random.Generator
    truth_ref: list  # [TrueGrasps of the scene as the policies may see it]
    scene_attempt: int = 0  # how many drawn scenes had an object roll off the table first
    settle_s: float = 0.0  # physics simulated for the scene to come to rest


def build_visuomotor_diagram(spec: VisuomotorSpec, model=None, meshcat=None, pool=None, observe=None,
                             time_step: float | None = None) -> VisuomotorSystem:
    """station (UR5e + gripper + wrist depth camera + objects) <- differential IK <- controller:

        camera.depth_image -> VisuomotorController.depth_image
        VisuomotorController.X_WE_desired -> DifferentialInverseKinematicsIntegrator -> arm.position
        VisuomotorController.gripper_position -> gripper.position

    The arm starts with the camera above the objects (joint positions from IK on the start pose).
    `pool` (key -> ObjectModel): the objects scenes are drawn from (default `trial_pool()`, the
    held-out shapes); `observe(depth, believed, system)`, if given, is called before every choice
    of the policy with the image it is given, the believed hand and this VisuomotorSystem (its
    context then at the time of the image). `time_step`: the plant's (None: the scenario's, 10 ms)."""
    from drake_grasp.core.control import make_diff_ik
    from drake_grasp.visuomotor.controller import MotionNoise, VisuomotorController
    from drake_grasp.visuomotor.dataset import hand_rotation
    from drake_grasp.visuomotor.cost import true_grasps
    from drake_grasp.visuomotor.station import (
        UR5E_LOWER, UR5E_UPPER, UR5E_VELOCITY_LIMITS, make_ur5e_control_plant, make_ur5e_station,
        set_arm_positions, solve_arm_for_tcp, visuomotor_scenario,
    )

    spec.validate()
    if model is None and spec.method in NETWORK_METHODS:
        model = default_model(spec.weights)
    control_plant = make_ur5e_control_plant()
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
    builder.AddSystem(station.diagram)
    ik, _ = make_diff_ik(station.scenario.plant.time_step, station.scenario.initial_arm_positions, control_plant,
                         UR5E_LOWER, UR5E_UPPER, UR5E_VELOCITY_LIMITS)
    ik.set_name("diff_ik")
    builder.AddSystem(ik)
    context_ref, truth_ref = [None], [true_grasps([(p.model, p.X_WO) for p in placed])]
    policy = build_policy(spec, model, rng, station, context_ref, truth_ref)
    if observe is not None:
        policy = _Observed(policy, observe)
    ctrl = builder.AddSystem(VisuomotorController(policy, start, spec.iterations,
                                                  MotionNoise() if spec.motion_noise else None, spec.seed))
    ctrl.set_name("visuomotor_controller")
    sd = station.diagram
    builder.Connect(sd.GetOutputPort("camera.depth_image"), ctrl.GetInputPort("depth_image"))
    builder.Connect(ctrl.GetOutputPort("X_WE_desired"), ik.GetInputPort("X_AE_desired"))
    builder.Connect(sd.GetOutputPort("arm.state"), ik.GetInputPort("robot_state"))
    false = builder.AddSystem(ConstantValueSource(AbstractValue.Make(False)))
    builder.Connect(false.get_output_port(), ik.GetInputPort("use_robot_state"))
    builder.Connect(ik.get_output_port(), sd.GetInputPort("arm.position"))
    builder.Connect(ctrl.GetOutputPort("gripper_position"), sd.GetInputPort("gripper.position"))
    diagram = builder.Build()
    diagram.set_name("visuomotor_trial")
    context = diagram.CreateDefaultContext()
    context_ref[0] = context
    set_arm_positions(station, context, q0)
    ik.SetPositions(ik.GetMyMutableContextFromRoot(context), q0)
    plant_ctx = station.plant.GetMyMutableContextFromRoot(context)
    for p in placed:
        station.plant.SetFreeBodyPose(plant_ctx, station.object_body(p.key), RigidTransform(p.X_WO))
    system = VisuomotorSystem(diagram, context, station, ctrl, ik, placed, start, rng, truth_ref, attempt, settle_s)
    if observe is not None:
        policy.system = system
    return system


class _Observed:
    """A policy that first shows each image to `observe` (with the built trial, `system`)."""

    def __init__(self, policy, observe):
        self.policy, self.observe, self.system = policy, observe, None

    def __call__(self, depth, hand, iteration):
        self.observe(depth, hand, self.system)
        return self.policy(depth, hand, iteration)

    def insist_on_clearance(self) -> bool:
        f = getattr(self.policy, "insist_on_clearance", None)
        return bool(f and f())


class SceneLeftTable(RuntimeError):
    pass


def settle_objects(station, q_arm, placed, rng) -> tuple[list, float]:
    """The objects' poses once at rest under physics with the arm held at q_arm (well above
    them; SETTLE_* bound the time): a procedural shape drawn standing on a tip or an end falls over here, before the trial,
    and not under the camera during the approach (then the truth the trial is judged against
    would be stale). Returns (new Placed objects, seconds simulated); raises SceneLeftTable if one
    leaves the table."""
    from dataclasses import replace as dc_replace

    from drake_grasp.visuomotor.station import hold_arm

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
        out.append(dc_replace(p, X_WO=X))
    return out, float(ctx.get_time())


def run_visuomotor_trial(spec: VisuomotorSpec, model=None, meshcat=None, pool=None, observe=None,
                         approach_only: bool = False, time_step: float | None = None) -> dict:
    """Builds and simulates one trial; returns its record (a dict). `pool`, `observe`, `time_step`:
    as in `build_visuomotor_diagram`; `approach_only`: end when the approach does (no grasp,
    success None)."""
    from drake_grasp.visuomotor.controller import Phase
    from drake_grasp.core.scene import footprint_radius
    from drake_grasp.visuomotor.cost import cost_to_go, true_grasps

    t_wall = time.perf_counter()
    system = build_visuomotor_diagram(spec, model, meshcat, pool, observe, time_step)
    diagram, context, station, ctrl = system.diagram, system.context, system.station, system.controller
    placed, start, rng, truth_ref = system.placed, system.start, system.rng, system.truth_ref
    sd = station.diagram
    init_distance = float(cost_to_go(start[None, :3], truth_ref[0].poses)[0])
    z0 = {p.key: p.X_WO[2, 3] for p in placed}

    sim = Simulator(diagram, context)
    sim.Initialize()
    status_port = ctrl.GetOutputPort("status")
    moved, move_info, final, q_closed = False, None, None, None
    move_at = spec.iterations // 3 if spec.scenario == "clutter-moving" else None
    t_sim = time.perf_counter()
    while context.get_time() < MAX_SIM_S:
        sim.AdvanceTo(context.get_time() + 0.1)
        st = status_port.Eval(ctrl.GetMyContextFromRoot(context))
        if move_at is not None and not moved and st.phase == Phase.APPROACH and st.iteration >= move_at:
            move_info = _move_target(station, context, placed, rng, footprint_radius)
            truth_ref[0] = true_grasps(_scene_now(station, context, placed))
            moved = True
        if final is None and st.phase >= Phase.DESCEND:
            hand = _actual_hand(station, context)
            # the scene as it is when the approach ends (an object may have been pushed by the
            # fingers or moved by the scenario)
            truth_now = true_grasps(_scene_now(station, context, placed))
            z0 = {p.key: station.plant.EvalBodyPoseInWorld(station.plant.GetMyContextFromRoot(context),
                                                           station.object_body(p.key)).translation()[2] for p in placed}
            if move_info is not None:
                target = station.object_body(move_info["object"])
                X_now = station.plant.EvalBodyPoseInWorld(station.plant.GetMyContextFromRoot(context), target)
                X_start = next(p.X_WO for p in placed if p.key == move_info["object"])
                move_info["displacement_in_plant_m"] = float(np.hypot(*(X_now.translation()[:2] - X_start[:2, 3])))
            final = {"hand": hand, "distance": float(cost_to_go(hand[None], truth_now.poses)[0]),
                     "iterations": st.iteration, "stop": st.stop_reason, "stop_distance_m": st.last_distance,
                     "stop_checks": st.stop_checks,
                     "believed_error_m": float(np.hypot(*(st.believed[:2] - hand[:2])))}
        if final is not None and st.centring is not None and "centring_m" not in final and st.phase >= Phase.CLOSE:
            # the stop's centring moved the hand during the descent: where it closes
            hand_c = _actual_hand(station, context)
            final["centring_m"] = [float(v) for v in st.centring[:2]]
            final["close_distance"] = float(cost_to_go(hand_c[None], truth_now.poses)[0])
        if q_closed is None and st.phase >= Phase.LIFT:  # what the fingers closed on, before the lift
            q_closed = float(station.plant.GetPositions(station.plant.GetMyContextFromRoot(context), station.gripper)[0])
        if st.phase == Phase.DONE or (approach_only and final is not None):
            break
    sim_wall = time.perf_counter() - t_sim
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    contacts = sd.GetOutputPort("contact_results").Eval(sd.GetMyContextFromRoot(context))
    inspector = station.scene_graph.model_inspector()
    body_of = {gid: int(station.plant.GetBodyFromFrameId(inspector.GetFrameId(gid)).index())
               for gid in inspector.GetAllGeometryIds()
               if station.plant.GetBodyFromFrameId(inspector.GetFrameId(gid)) is not None}
    fingers = station.finger_bodies()
    held, lifts = None, {}
    for p in placed:
        body = station.object_body(p.key)
        z = station.plant.EvalBodyPoseInWorld(plant_ctx, body).translation()[2]
        touching = body_contacts(contacts, body_of, body.index())
        n_fingers = sum(int(f.index()) in touching for f in fingers)
        lifts[p.key] = {"rise_m": float(z - z0[p.key]), "fingers_touching": n_fingers}
        if z - z0[p.key] >= LIFT_SUCCESS_HEIGHT and n_fingers == 2:
            held = p.key
    st = status_port.Eval(ctrl.GetMyContextFromRoot(context))
    return {
        "key": spec.key, **asdict(spec), "objects": [p.key for p in placed],
        "success": None if approach_only else held is not None, "held": held, "lifts": lifts,
        "gripper_q": float(station.plant.GetPositions(plant_ctx, station.gripper)[0]),
        "gripper_q_closed": q_closed,
        "failure": ("approach_only" if approach_only else None if held is not None
                    else "not_finished" if st.phase != Phase.DONE else "not_lifted"),
        "init_distance_m": init_distance,
        "final_distance_m": final["distance"] if final else None,
        "iterations_run": final["iterations"] if final else st.iteration,
        "stop": final["stop"] if final else "timeout",
        "stop_distance_m": final["stop_distance_m"] if final else None,
        "stop_checks": final["stop_checks"] if final else None,
        "believed_error_m": final["believed_error_m"] if final else None,
        **({"centring_m": final["centring_m"], "close_distance_m": final["close_distance"]}
           if final and "centring_m" in final else {}),
        "true_grasps": len(truth_ref[0]),
        "scene_attempt": system.scene_attempt, "settle_s": system.settle_s,
        "moved": move_info,
        "sim_s": float(context.get_time()), "sim_wall_s": sim_wall, "wall_s": time.perf_counter() - t_wall,
    }


def _move_target(station, context, placed, rng, footprint_radius):
    """Pushes the object nearest the hand 3-5 cm across the table (and turns it), clear of the others."""
    plant = station.plant
    plant_ctx = plant.GetMyMutableContextFromRoot(context)
    hand = _actual_hand(station, context)
    poses = {p.key: plant.EvalBodyPoseInWorld(plant_ctx, station.object_body(p.key)) for p in placed}
    target = min(placed, key=lambda p: np.hypot(*(poses[p.key].translation()[:2] - hand[:2])))
    X = poses[target.key]
    r = footprint_radius(target.model, X.GetAsMatrix4())
    for _ in range(30):
        ang = rng.uniform(-math.pi, math.pi)
        dist = rng.uniform(*MOVE_DISTANCE)
        xy = X.translation()[:2] + dist * np.array([math.cos(ang), math.sin(ang)])
        if all(np.hypot(*(xy - poses[p.key].translation()[:2])) > r + footprint_radius(p.model, poses[p.key].GetAsMatrix4()) + 0.004
               for p in placed if p.key != target.key):
            from pydrake.math import RotationMatrix

            yaw = rng.uniform(-math.radians(30), math.radians(30))
            R = RotationMatrix.MakeZRotation(yaw) @ X.rotation()
            plant.SetFreeBodyPose(plant_ctx, station.object_body(target.key),
                                  RigidTransform(R, [xy[0], xy[1], X.translation()[2]]))
            plant.SetFreeBodySpatialVelocity(plant_ctx, station.object_body(target.key), SpatialVelocity.Zero())
            return {"object": target.key, "distance_m": float(dist), "yaw_deg": math.degrees(yaw),
                    "at_s": float(context.get_time())}
    return None


# ---- campaigns ---------------------------------------------------------------------------------
def trial_seed(seed: int, scenario: str, trial: int) -> int:
    # The same scenes for every method and noise setting: methods are compared on equal ground.
    return zlib.crc32(f"{seed}:{scenario}:{trial}".encode())


def visuomotor_specs(scenario: str, method: str, trials: int, seed: int = 0, iterations: int = 75,
                     motion_noise: bool = False, weights=None) -> list[VisuomotorSpec]:
    """`weights` (network methods only: a file or several, combined by control.visuomotor.ENSEMBLE;
    None: the default pair) is recorded in each spec, and its SHA-256 in the campaign's config."""
    weights = None if weights is None else tuple(weight_paths(weights))
    specs = [VisuomotorSpec(scenario, method, t, trial_seed(seed, scenario, t), iterations, motion_noise, weights)
             for t in range(trials)]
    for s in specs[:1]:
        s.validate()
    return specs


def is_divergence(error: BaseException) -> bool:
    """Whether an exception of a trial is the contact solve diverging (Drake's NaN checks: the
    solver's line search, SceneGraph's pose inputs), not a bug. The project's own RuntimeErrors
    (weights, store, a scene off the table) are not."""
    from drake_grasp.core.store import StoreError
    from drake_grasp.core.errors import WeightsError

    if not isinstance(error, RuntimeError) or isinstance(error, (WeightsError, StoreError, SceneLeftTable)):
        return False
    return any(m in str(error) for m in _DIVERGENCE_MARKS)


def run_trial_record(spec: VisuomotorSpec, run=None) -> dict:
    """A trial's record, whatever happens: a diverged contact solve is run again once at
    RETRY_TIME_STEP (the record's `physics_retry` says so and keeps the first error); any other
    exception, or a second failure, becomes an error record (a bug, not an outcome: kept visible in
    the results). `run(spec, time_step)`: the trial (default `run_visuomotor_trial`)."""
    run = run or (lambda s, time_step: run_visuomotor_trial(s, time_step=time_step))

    def error_record(e):
        return {"key": spec.key, **asdict(spec), "success": False, "failure": f"error: {type(e).__name__}: {e}",
                "traceback": traceback.format_exc(limit=5)}

    try:
        return run(spec, None)
    except Exception as e:
        if not is_divergence(e):
            return error_record(e)
        retry = {"time_step": RETRY_TIME_STEP, "first_error": error_record(e)["failure"][:500]}
    try:
        rec = run(spec, RETRY_TIME_STEP)
    except Exception as e:
        rec = error_record(e)
    rec["physics_retry"] = retry
    return rec


def _run_spec(spec: VisuomotorSpec):
    import torch

    torch.set_num_threads(1)
    return asdict(spec), run_trial_record(spec)


def trial_seed_of(specs) -> int | None:
    first = [s for s in specs if s.trial == 0]
    return first[0].seed if first else None


def campaign_name(scenario: str, method: str, motion_noise: bool) -> str:
    return f"visuomotor/{scenario}/{method}/{'noise' if motion_noise else 'clean'}"


def campaign_config(specs: list[VisuomotorSpec], weights=None) -> dict:
    """What a campaign's trials depend on; resuming a campaign with another config is refused."""
    s0 = specs[0]
    config = {"scenario": s0.scenario, "method": s0.method, "motion_noise": s0.motion_noise,
              # trial seeds derive from (seed, scenario, trial): trial 0's identifies the campaign's
              # seed, and a campaign may grow (more trials) on resume
              "iterations": s0.iterations, "trial0_seed": trial_seed_of(specs),
              # trials of scenes that did not settle first (before SCENE_VERSION 2) are not comparable
              "scene_version": SCENE_VERSION,
              # the stop and the grasp motion, shared by every method
              "controller_version": CONTROLLER_VERSION}
    from drake_grasp.visuomotor.controller import (
        CLOSE_SPEED,
        FINGER_CLEARANCE,
        PRESHAPE_HALF_OPEN,
        SMOOTH_PHASES,
        STOP_CENTRING,
    )

    # the gripper pre-shape and the close's speed (campaigns of version 2 carry no such keys:
    # fully open, a step)
    if PRESHAPE_HALF_OPEN is not None:
        config["preshape_half_open"] = PRESHAPE_HALF_OPEN
    if CLOSE_SPEED:
        config["close_speed_m_s"] = CLOSE_SPEED
    if SMOOTH_PHASES:  # off by default (campaigns before it carry no such key)
        config["smooth_phases"] = sorted(SMOOTH_PHASES)
    if STOP_CENTRING:  # off by default (likewise)
        config["stop_centring_m"] = STOP_CENTRING
    if FINGER_CLEARANCE is not None:  # off by default (likewise)
        config["finger_clearance_m"] = FINGER_CLEARANCE
    from drake_grasp.visuomotor.cost import METRIC_VERSION

    # the recorded distances to the closest true grasp (and the oracle's cost) are of this metric
    # (campaigns without the key: version 1)
    if METRIC_VERSION != 1:
        config["metric_version"] = METRIC_VERSION
    if s0.method in NETWORK_METHODS:
        # trials of other weights or of another way of using them are not comparable either
        config["network"] = network_identity(weights)
    elif s0.method == "oracle":
        config["policy_version"] = NETWORK_POLICY_VERSION  # the oracle commits to its goal as ctr does
    return config


def run_campaign(specs: list[VisuomotorSpec], out_dir, workers: int = 2, resume: bool = False,
                 progress: bool = True, retry_errors: bool = False, reuse=()) -> list[dict]:
    """retry_errors (with resume): stored error trials are run again (as `run_trial_record` would
    now: trials stored before RETRY_TIME_STEP existed kept the divergence as an error).
    reuse: results folders whose trials of the same campaign and config are copied rather than run
    (gpd's config names no network, so a folder run with other weights has the same gpd rows)."""
    from drake_grasp.core.store import run_stored_campaign

    s0 = specs[0]
    return run_stored_campaign(out_dir, campaign_name(s0.scenario, s0.method, s0.motion_noise), campaign_config(specs, s0.weights),
                               specs, _run_spec, workers, resume, progress, retry_errors=retry_errors, reuse=reuse)


CLOSED_Q = 0.002  # m: a finger this near the centre line has closed on nothing


def failure_kind(record: dict) -> str | None:
    """What a failed trial's record shows happened (None for a success): "error" (the simulation
    failed), "two lifted" (two or more objects rose, none held by both fingers), "not held" (one
    rose without both fingers on it), "dropped" (the gripper closed on something and shut fully
    during the lift: the object slid or turned out of the pads; records before `gripper_q_closed`
    count these as closing on nothing), "closed on nothing" (the gripper shut fully), "not lifted"
    (it closed on something that did not rise)."""
    if record.get("success"):
        return None
    if str(record.get("failure", "")).startswith("error"):
        return "error"
    risen = [v for v in record.get("lifts", {}).values() if v["rise_m"] >= LIFT_SUCCESS_HEIGHT]
    if len(risen) >= 2:
        return "two lifted"
    if risen:
        return "not held"
    if record.get("gripper_q", 1.0) >= CLOSED_Q:
        return "not lifted"
    return "dropped" if (record.get("gripper_q_closed") or 0.0) >= CLOSED_Q else "closed on nothing"


def summarise(records: list[dict]) -> dict:
    from drake_grasp.core.stats import wilson

    n = len(records)
    k = sum(1 for r in records if r.get("success"))
    lo, hi = wilson(k, n)
    fd = [r["final_distance_m"] for r in records if r.get("final_distance_m") is not None]
    idist = [r["init_distance_m"] for r in records if r.get("init_distance_m") is not None]
    errors = sum(1 for r in records if str(r.get("failure", "")).startswith("error"))
    return {"trials": n, "successes": k, "success_rate": k / n if n else None, "success_rate_ci95": [lo, hi],
            "mean_final_distance_m": float(np.mean(fd)) if fd else None,
            "mean_init_distance_m": float(np.mean(idist)) if idist else None, "errors": errors,
            "physics_retries": sum(1 for r in records if r.get("physics_retry")),
            "failure_kinds": dict(Counter(k for k in map(failure_kind, records) if k))}
