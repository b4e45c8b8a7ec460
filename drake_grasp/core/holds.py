"""Ground truth that holds (issue 33, point 4; as ACRONYM does for its grasps): one antipodal grasp
executed in a gripper-only physics scene, and labelled by whether the object stays in the jaws.

The scene: the project's parallel-jaw gripper (sdf/parallel_jaw_gripper.sdf, the same pads,
stroke and 15 N finger force as the cells) pointing straight down on a mount with four
PD-actuated joints (x, y, z and a rotation about the vertical). The object floats free with its
weight off while the jaws close at the grasp, so that no table is needed. Then its weight is applied
(through the plant's applied-force port, straight down), the mount lifts it and turns it through
the stability sweep, as the Niryo protocol does. The grasp is held when the object moved less than
`max_slip_m` relative to the pads from the end of the close to the end of the sweep.

What this models: a grasp approached from above, with gravity along the approach (the pipelines'
vertical approach). A grasp is given in the object's frame O as its centre, closing axis and
approach direction (core.antipodal's grasps with an approach).

One scene per object (`HoldScene(model)`), reused for each grasp with a fresh context;
`hold_labels` runs many grasps (core.jobs.map_jobs: local pool or Ray) and caches their labels.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import AddMultibodyPlant, ExternallyAppliedSpatialForce
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, SpatialInertia, UnitInertia
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_grasp.core import assets
from drake_grasp.core.cell import FINGER_JOINTS, configure_robot, make_parser
from drake_grasp.core.errors import is_divergence
from drake_grasp.core.scenario import default_plant_config

GRAVITY = 9.81
MOUNT_JOINTS = ("x", "y", "z", "turn")
_MOUNT_KP = (4.0e4, 4.0e4, 4.0e4, 2.0e3)
_MOUNT_KD = (2.0e3, 2.0e3, 2.0e3, 1.0e2)
# the gripper pointing down: its approach (+z of its base) along world -z
_R_MOUNT_BASE = RotationMatrix.MakeXRotation(math.pi)


@dataclass(frozen=True)
class HoldTest:
    """The motions of one hold test (seconds, metres, degrees) and its verdict's threshold."""

    close_s: float = 0.6
    settle_s: float = 0.3
    lift_m: float = 0.10
    lift_s: float = 0.8
    sweep_deg: float = 140.0
    sweep_s: float = 2.4  # 0 -> +sweep -> -sweep -> 0
    max_slip_m: float = 0.01
    # A table's grasps that nearly coincide share one execution (build_tables, share_groups): a grasp
    # whose closing point is within share_radius_m of a tested grasp's and whose closing axis is within
    # share_angle_deg of its axis takes that grasp's label. 0, 0: every grasp is executed.
    share_radius_m: float = 0.0
    share_angle_deg: float = 0.0

    def duration(self) -> float:
        return self.close_s + self.settle_s + self.lift_s + self.sweep_s + self.settle_s

    @property
    def shares(self) -> bool:
        return self.share_radius_m > 0.0 or self.share_angle_deg > 0.0

    def as_config(self) -> dict:
        """The fields that decide the labels; the sharing ones only where a table shares (so the
        tables built before sharing existed keep their names)."""
        c = asdict(self)
        if not self.shares:
            del c["share_radius_m"], c["share_angle_deg"]
        return c


@dataclass(frozen=True)
class HoldResult:
    held: bool
    slip_m: float  # how far the object moved relative to the TCP after the close
    opening_m: float  # the jaws' opening at the end (0: closed on nothing)


class _Weight(LeafSystem):
    """The object's weight, straight down at its centre of mass, from time t_on."""

    def __init__(self, body, mass: float, t_on: float):
        super().__init__()
        self._body, self._t_on = body.index(), float(t_on)
        self._p_BoBcm = body.default_com()
        self._f = np.array([0.0, 0.0, -mass * GRAVITY])
        self.DeclareAbstractOutputPort("forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc)

    def _calc(self, context, output):
        f = ExternallyAppliedSpatialForce()
        f.body_index = self._body
        f.p_BoBq_B = self._p_BoBcm
        on = context.get_time() >= self._t_on
        f.F_Bq_W = SpatialForce(np.zeros(3), self._f if on else np.zeros(3))
        output.set_value([f])


class HoldScene:
    """The gripper-only scene for one object model (catalogue, procedural or imported)."""

    def __init__(self, model, test: HoldTest | None = None, time_step: float | None = None):
        self.model, self.test = model, test or HoldTest()
        b = DiagramBuilder()
        config = default_plant_config()
        if time_step is not None:  # the retry of a diverged contact solve (run_guarded)
            config.time_step = time_step
        plant, _sg = AddMultibodyPlant(config, b)
        parser = make_parser(plant)
        mount = plant.AddModelInstance("mount")
        parent = plant.world_body()
        inertia = SpatialInertia(0.5, np.zeros(3), UnitInertia.SolidSphere(0.02))
        joints = []
        for k, name in enumerate(MOUNT_JOINTS):
            link = plant.AddRigidBody(f"mount_{name}", mount, inertia)
            F = parent.body_frame()
            if name == "turn":
                j = plant.AddJoint(RevoluteJoint(name, F, link.body_frame(), [0.0, 0.0, 1.0], damping=0.0))
            else:
                j = plant.AddJoint(PrismaticJoint(name, F, link.body_frame(), np.eye(3)[k], damping=0.0))
            plant.AddJointActuator(f"{name}_motor", j)
            joints.append(j)
            parent = link
        gripper = parser.AddModelsFromString(assets.gripper_sdf(), "sdf")[0]
        plant.WeldFrames(parent.body_frame(), plant.GetFrameByName("base", gripper), RigidTransform(_R_MOUNT_BASE))
        # the mount as the cells' arm: weightless, PD-actuated; the fingers' gains and coupling as theirs
        configure_robot(plant, mount, gripper, [f"{n}_motor" for n in MOUNT_JOINTS], _MOUNT_KP, _MOUNT_KD)
        obj = parser.AddModelsFromString(assets.object_sdf(model), "sdf")[0]
        plant.set_gravity_enabled(obj, False)  # its weight comes through _Weight after the close
        plant.Finalize()
        self._body = plant.GetBodyByName("body", obj)
        weight = b.AddSystem(_Weight(self._body, model.mass(), self.test.close_s))
        b.Connect(weight.get_output_port(), plant.get_applied_spatial_force_input_port())
        self._mount_src = b.AddSystem(TrajectorySource(PiecewisePolynomial(np.zeros(4)), output_derivative_order=1))
        self._finger_src = b.AddSystem(TrajectorySource(PiecewisePolynomial(np.zeros(2)), output_derivative_order=1))
        b.Connect(self._mount_src.get_output_port(), plant.get_desired_state_input_port(mount))
        b.Connect(self._finger_src.get_output_port(), plant.get_desired_state_input_port(gripper))
        self.plant, self.mount, self.gripper, self.object = plant, mount, gripper, obj
        self._joints = joints
        self._fingers = [plant.GetJointByName(j, gripper) for j in FINGER_JOINTS]
        self._tcp = plant.GetFrameByName("tcp", gripper)
        self.diagram = b.Build()
        self._X_MT = RigidTransform(_R_MOUNT_BASE) @ self._tcp.GetFixedPoseInBodyFrame()  # TCP in the last link

    def run(self, center_O, axis_O, approach_O, width: float) -> HoldResult:
        """Executes one grasp of the object: the TCP at `center_O`, the jaws closing along
        `axis_O`, approaching along `approach_O` (unit vectors in O), opened to `width` + 2 cm."""
        t = self.test
        d = np.asarray(approach_O, float)
        d = d / np.linalg.norm(d)
        a = np.asarray(axis_O, float)
        a = a - (a @ d) * d  # the closing axis made perpendicular to the approach
        a = a / np.linalg.norm(a)
        # the grasp frame G in O: y the closing axis, z the approach (the TCP frame's axes)
        R_OG = RotationMatrix(np.column_stack([np.cross(a, d), a, d]))
        X_OG = RigidTransform(R_OG, np.asarray(center_O, float))
        z0 = 0.3
        X_WT = RigidTransform([0.0, 0.0, z0]) @ self._X_MT  # the mount at (0, 0, z0, 0)
        X_WO = X_WT @ X_OG.inverse()

        t1 = t.close_s + t.settle_s
        t2 = t1 + t.lift_s
        s = math.radians(t.sweep_deg)
        leg = t.sweep_s / 4
        times = [0.0, t1, t2, t2 + leg, t2 + 3 * leg, t2 + 4 * leg, t.duration()]
        knots = np.array([[0, 0, z0, 0], [0, 0, z0, 0], [0, 0, z0 + t.lift_m, 0], [0, 0, z0 + t.lift_m, s],
                          [0, 0, z0 + t.lift_m, -s], [0, 0, z0 + t.lift_m, 0], [0, 0, z0 + t.lift_m, 0]], float).T
        self._mount_src.UpdateTrajectory(PiecewisePolynomial.FirstOrderHold(times, knots))
        q_open = min(width / 2 + 0.01, assets.GRIPPER_MAX_Q)
        fingers = np.array([[q_open, q_open], [0.0, 0.0], [0.0, 0.0]]).T
        self._finger_src.UpdateTrajectory(PiecewisePolynomial.FirstOrderHold([0.0, t.close_s, t.duration()], fingers))

        ctx = self.diagram.CreateDefaultContext()
        pc = self.plant.GetMyMutableContextFromRoot(ctx)
        for j, q in zip(self._joints, (0.0, 0.0, z0, 0.0)):
            j.set_angle(pc, q) if isinstance(j, RevoluteJoint) else j.set_translation(pc, q)
        for j in self._fingers:
            j.set_translation(pc, q_open)
        self.plant.SetFreeBodyPose(pc, self._body, X_WO)
        sim = Simulator(self.diagram, ctx)
        sim.Initialize()
        sim.AdvanceTo(t.close_s)
        p0 = self._p_TO(pc)
        sim.AdvanceTo(t.duration())
        slip = float(np.linalg.norm(self._p_TO(pc) - p0))
        opening = float(sum(j.get_translation(pc) for j in self._fingers))
        return HoldResult(bool(slip <= t.max_slip_m and opening > 0.002), slip, opening)

    def _p_TO(self, pc) -> np.ndarray:
        X_WT = self.plant.CalcRelativeTransform(pc, self.plant.world_frame(), self._tcp)
        return (X_WT.inverse() @ self.plant.EvalBodyPoseInWorld(pc, self._body)).translation()


# ---- where a fixed vertical grasp motion closes ---------------------------------------------------
def _down_hits(origins, tri, lo_xy, hi_xy, margin: float = 1e-7) -> np.ndarray:
    """(R,) distance along straight-down rays from `origins` to the nearest triangle of `tri` (inf
    where none is met). A vertical ray can only meet a triangle whose (x, y) bounding box holds the
    ray's (x, y): the triangles no ray can meet (boxes grown by `margin`, far beyond Moller-Trumbore's
    rounding) are left out before the exact test, which gives the same numbers as testing them all
    (benchmarks/tested_grasps_speed.py measures both)."""
    from drake_grasp.core.antipodal import _ray_hits

    x, y = origins[:, :1], origins[:, 1:2]
    near = np.flatnonzero(((lo_xy[:, 0] - margin <= x) & (x <= hi_xy[:, 0] + margin) & (lo_xy[:, 1] - margin <= y)
                           & (y <= hi_xy[:, 1] + margin)).any(axis=0))
    if not len(near):
        return np.full(len(origins), np.inf)
    return _ray_hits(origins, np.tile(DOWN, (len(origins), 1)), tri[near]).min(axis=1)


def executed_grasps(model, grasps, approach_O, window, grasp_depth_m: float, min_tcp_z_m: float, width):
    """The grasps (core.antipodal.AntipodalGrasps in O) as a fixed vertical grasp motion executes
    them, for an object whose downward approach in its frame is approach_O: the same closing axis
    and (x, y) across the approach; the pads' centre grasp_depth_m below the highest surface within
    the window under the TCP (where the motion reads the object's top), and at least min_tcp_z_m
    above the table (the object's lowest point in this orientation); where no ray of the window
    meets the object, the grasp's own height. window(axes, widths) -> (B, K, 2): the window's
    points as (x, y) offsets from each grasp's centre, given the closing axes (B, 3) and widths
    (B,) in the frame where the approach points down; width(widths) -> (N,): how far the jaws open.
    The top is found by casting rays straight down on the object's mesh."""
    from drake_grasp.core.antipodal import AntipodalGrasps, object_mesh

    d = np.asarray(approach_O, float) / np.linalg.norm(approach_O)
    v, cos = np.cross(d, DOWN), float(d @ DOWN)  # R: d -> down (Rodrigues; d = up is a half turn)
    if np.linalg.norm(v) < 1e-9:
        R = np.eye(3) if cos > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        R = np.eye(3) + K + K @ K / (1 + cos)
    V, F, _ = object_mesh(model)
    tri = (V @ R.T)[F]
    lo_xy, hi_xy = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
    table = float((V @ R.T)[:, 2].min())
    top0 = float((V @ R.T)[:, 2].max()) + 0.01
    cw = grasps.center @ R.T
    aw = grasps.axis @ R.T
    z = cw[:, 2].copy()
    for s0 in range(0, len(cw), 32):
        block = cw[s0:s0 + 32]
        offsets = np.asarray(window(aw[s0:s0 + 32], grasps.width[s0:s0 + 32]), float)
        k = offsets.shape[1]
        xy = block[:, None, :2] + offsets
        origins = np.concatenate([xy, np.full((len(block), k, 1), top0)], axis=2).reshape(-1, 3)
        t = np.concatenate([_down_hits(origins[i:i + k], tri, lo_xy, hi_xy)  # one grasp's window at a time
                            for i in range(0, len(origins), k)]).reshape(len(block), k)
        seen = np.isfinite(t).any(axis=1)
        top = top0 - np.where(np.isfinite(t), t, np.inf).min(axis=1)
        z[s0:s0 + len(block)] = np.where(seen, np.maximum(top - grasp_depth_m, table + min_tcp_z_m), block[:, 2])
    cw = np.column_stack([cw[:, :2], z])
    return AntipodalGrasps(cw @ R, grasps.axis, np.asarray(width(grasps.width), float))


# ---- many grasps: parallel, cached ---------------------------------------------------------------
CHUNK = 16  # grasps per job
RETRY_TIME_STEP = 0.005  # a diverged contact solve is run again at this plant step (as the trials do)
_WORKER: dict = {}


def run_guarded(scenes: dict, model, test: HoldTest, c, a, d, w) -> HoldResult:
    """scene.run, where a diverged contact solve (Drake's SAP not converging, NaN checks) is run
    again once at RETRY_TIME_STEP; diverging twice, the grasp is not held (slip NaN): a grasp whose
    physics cannot be solved is no ground truth. `scenes` caches the two scenes ("main", "retry")."""
    if "main" not in scenes:
        scenes["main"] = HoldScene(model, test)
    try:
        return scenes["main"].run(c, a, d, w)
    except RuntimeError as e:
        if not is_divergence(e):
            raise
    if "retry" not in scenes:
        scenes["retry"] = HoldScene(model, test, time_step=RETRY_TIME_STEP)
    try:
        return scenes["retry"].run(c, a, d, w)
    except RuntimeError as e:
        if not is_divergence(e):
            raise
    return HoldResult(False, float("nan"), float("nan"))


def _init_worker(test: HoldTest) -> None:
    _WORKER.clear()
    _WORKER["test"] = test


def _run_job(job):
    """One job of hold_labels or build_tables: (tag, start, model, centres, axes, approaches, widths)
    -> (tag, start, held, slip_m). A worker keeps one object's scenes at a time: jobs come object by
    object."""
    tag, start, model, center, axis, approach, width = job
    key = (model.name, assets.object_sdf(model))
    if _WORKER.get("key") != key:
        _WORKER["key"], _WORKER["scenes"] = key, {}
    rs = [run_guarded(_WORKER["scenes"], model, _WORKER["test"], c, a, d, w)
          for c, a, d, w in zip(center, axis, approach, width)]
    return tag, start, np.array([r.held for r in rs], dtype=bool), np.array([r.slip_m for r in rs])


def _jobs(tag, model, center, axis, approach, width) -> list:
    return [(tag, s, model, center[s:s + CHUNK], axis[s:s + CHUNK], approach[s:s + CHUNK], width[s:s + CHUNK])
            for s in range(0, len(center), CHUNK)]


def _labels_file(cache_dir, model, center, axis, approach, width, test: HoldTest) -> Path:
    return Path(cache_dir) / f"holds_{labels_key(model, center, axis, approach, width, test)[:24]}.npz"


def _write_labels(path: Path, held, slip, tested=None) -> None:
    from drake_grasp.core.jobs import write_files

    buf = io.BytesIO()
    np.savez(buf, held=held, slip_m=slip, **({} if tested is None else {"tested": tested}))
    write_files(path.parent, {path.name: buf.getvalue()})


def share_groups(center, axis, radius_m: float, angle_deg: float, seed: int = 0) -> np.ndarray:
    """(N,) index of the grasp whose execution each grasp shares (itself where it is tested). Greedy
    in a seeded order: a grasp not yet in a group is tested and takes every ungrouped grasp whose
    closing point is within radius_m of its own and whose closing axis is within angle_deg of its own
    (the axis's sign ignored). benchmarks/hold_neighbours.py measures how often a shared label
    differs from the grasp's own."""
    center, axis = np.asarray(center, float), np.asarray(axis, float)
    n = len(center)
    rep = np.full(n, -1)
    cos_a = math.cos(math.radians(angle_deg))
    for i in np.random.default_rng(seed).permutation(n):
        if rep[i] >= 0:
            continue
        near = (rep < 0) & (np.linalg.norm(center - center[i], axis=1) <= radius_m) & (np.abs(axis @ axis[i]) >= cos_a)
        rep[near] = i
    return rep


def executions(center, axis, test: HoldTest) -> tuple:
    """(rep, run) of a table's candidates under `test`: rep as share_groups (None where the test does
    not share) and the indices of the grasps executed (every one where it does not)."""
    if not test.shares:
        return None, np.arange(len(center))
    rep = share_groups(center, axis, test.share_radius_m, test.share_angle_deg)
    return rep, np.flatnonzero(rep == np.arange(len(rep)))


def labels_key(model, center, axis, approach, width, test: HoldTest) -> str:
    """What decides the labels: the object's and the gripper's models, the test, the plant's
    configuration and the grasps themselves (SHA-256, hex)."""
    h = hashlib.sha256()
    for part in (assets.object_sdf(model), assets.gripper_sdf(), json.dumps(test.as_config(), sort_keys=True),
                 repr(default_plant_config())):
        h.update(part.encode())
    for arr in (center, axis, approach, width):
        h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    return h.hexdigest()


def hold_labels(model, center, axis, approach, width, test: HoldTest | None = None, workers: int = 1,
                cache_dir=None, executor: str = "local", address: str | None = None, progress=None) -> dict:
    """Executes every grasp ((N, 3) centres, closing axes and approaches in O, or one (3,) approach
    for all; (N,) widths) in the gripper-only scene. Returns {"held": (N,) bool, "slip_m": (N,)}.
    With `cache_dir`, the labels are kept in a file named by labels_key and read back on the next
    call with the same inputs (a changed object, gripper, test or grasp set is a new file), and an
    interrupted call (Ctrl-C, SIGTERM: core.store.Interrupted; a failed job) keeps the grasps it
    executed beside that file (partial_path), so the same call again executes only the others.
    progress(done, total) is called as chunks finish. Every grasp is executed: sharing (HoldTest's
    share_* fields) is build_tables'."""
    test = test or HoldTest()
    center, axis = np.atleast_2d(np.asarray(center, float)), np.atleast_2d(np.asarray(axis, float))
    n = len(center)
    approach = np.broadcast_to(np.asarray(approach, float), (n, 3)).copy()
    width = np.broadcast_to(np.asarray(width, float), (n,)).copy()
    if cache_dir is None:
        p = _pending(None, None, np.arange(n))
    else:
        path = _labels_file(cache_dir, model, center, axis, approach, width, test)
        if path.exists():
            with np.load(path) as z:
                return {"held": z["held"], "slip_m": z["slip_m"]}
        p = _pending(path, None, np.arange(n))
    if p["path"] is not None and not p["left"]:  # an earlier call executed every grasp and stopped before writing
        _finish_table(p)
    todo = p["todo"]
    jobs = _jobs(0, model, center[todo], axis[todo], approach[todo], width[todo])

    def kept():
        return (f"interrupted: {int(p['done'].sum())} of {n} grasps of {model.name} executed"
                + ("" if p["path"] is None else f", kept beside {p['path']}; the same call runs the rest"))

    _execute({0: p}, jobs, test, workers, executor, address, kept, progress, jobs_per_worker=None)
    return {"held": p["held"], "slip_m": p["slip"]}


def _pending(path: Path | None, rep, run) -> dict:
    """The state of one table being executed: its `run` executions (held, slip, done), with what an
    interrupted call kept beside `path` (_read_partial) already done, and `todo`, the rest."""
    p = (None if path is None else _read_partial(path, len(run))) or {
        "held": np.zeros(len(run), bool), "slip": np.zeros(len(run)), "done": np.zeros(len(run), bool)}
    p.update(path=path, rep=rep, run=run, todo=np.flatnonzero(~p["done"]))
    p["left"] = len(p["todo"])
    return p


def _execute(pending: dict, jobs: list, test: HoldTest, workers: int, executor: str, address, kept, progress,
             jobs_per_worker=64, built: set | None = None) -> set:
    """Runs `jobs` (tagged by their table's key in `pending`, _jobs) and fills the tables' results;
    a table whose executions are all done is written (_finish_table) and its key added to `built`.
    Ctrl-C or SIGTERM raises core.store.Interrupted(kept()); then, or when a job fails, every
    unfinished table's executed grasps are kept beside it (_write_partial)."""
    from drake_grasp.core.jobs import interruptible, map_jobs

    built = set() if built is None else built
    total = sum(p["left"] for t, p in pending.items() if t not in built)
    done = 0
    results = map_jobs(_run_job, jobs, workers, _init_worker, (test,), executor=executor, address=address,
                       jobs_per_worker=jobs_per_worker)
    finished = False
    try:
        for t, start, h, s in interruptible(results, kept):
            p = pending[t]
            at = p["todo"][start:start + len(h)]  # the results' places among the table's executions
            p["held"][at], p["slip"][at], p["done"][at] = h, s, True
            p["left"] -= len(h)
            done += len(h)
            if p["left"] == 0 and p["path"] is not None:
                _finish_table(p)
                built.add(t)
            if progress:
                progress(done, total)
        finished = True
    finally:
        if not finished:  # Ctrl-C, SIGTERM or a failed job: what ran stays for the rerun
            for t, p in pending.items():
                if t not in built and p["path"] is not None and p["done"].any():
                    _write_partial(p)
    return built


# ---- hold tables: one object's grasp set, labelled for one approach ----------------------------
# A dataset's scenes place an object in one of a few orientations, then turn it about the vertical
# and move it: the approach straight down, seen in the object's frame, depends on the orientation
# alone, and so does which of its antipodal grasps a downward gripper can close on (closing axis
# within MAX_AXIS_TILT_DEG of horizontal) and whether each holds. One table per object x approach,
# built once (`build_tables`: every grasp of every table, one pool) and read back by `hold_mask`.
MAX_AXIS_TILT_DEG = 15.0  # as core.antipodal.grasps_in_world
DOWN = np.array([0.0, 0.0, -1.0])


class MissingHoldTable(Exception):
    """hold_mask found no table for an object and approach (and was not asked to build one)."""


def approach_in_object(R_WO) -> np.ndarray:
    """The downward approach in the object's frame, rounded to 1e-6 so that every placement of the
    same orientation (any yaw, any position) gives the same vector, hence the same table."""
    d = np.asarray(R_WO, float).T @ DOWN
    return np.round(d / np.linalg.norm(d), 6) + 0.0  # + 0.0: no negative zeros in the key


def pool_approaches(pool: dict) -> list:
    """[(key, model, approach_O)]: each pool object's distinct downward approaches over the
    orientations a dataset places it in (core.scene.orientations), one hold table each."""
    from drake_grasp.core.scene import orientations, resting_pose

    out = []
    for key, model in pool.items():
        seen = set()
        for rpy in orientations(key, model):
            d = approach_in_object(resting_pose(model, rpy, 0.0, (0.0, 0.0))[:3, :3])
            if d.tobytes() not in seen:
                seen.add(d.tobytes())
                out.append((key, model, d))
    return out


def candidates(grasps, approach_O, max_axis_tilt_deg: float = MAX_AXIS_TILT_DEG) -> np.ndarray:
    """Indices of the grasps a gripper approaching along approach_O can close on: closing axis within
    max_axis_tilt_deg of perpendicular to the approach (what grasps_in_world checks first)."""
    d = np.asarray(approach_O, float)
    return np.flatnonzero(np.abs(grasps.axis @ d) <= math.sin(math.radians(max_axis_tilt_deg)) + 1e-12)


def _table_inputs(grasps, approach_O):
    idx = candidates(grasps, approach_O)
    return idx, grasps.center[idx], grasps.axis[idx], np.tile(np.asarray(approach_O, float), (len(idx), 1)), grasps.width[idx]


def table_path(cache_dir, model, grasps, approach_O, test: HoldTest | None = None) -> Path:
    """Where hold_labels keeps the table of these grasps (the same file it reads and writes)."""
    _, c, a, d, w = _table_inputs(grasps, approach_O)
    return _labels_file(cache_dir, model, c, a, d, w, test or HoldTest())


def hold_mask(model, grasps, approach_O, cache_dir, test: HoldTest | None = None) -> np.ndarray:
    """(N,) bool over `grasps` (core.antipodal.AntipodalGrasps in O): True where the grasp is a
    candidate for the approach and held in the gripper-only test, read from its table in cache_dir
    (MissingHoldTable where there is none: build_tables makes them)."""
    test = test or HoldTest()
    idx, c, a, d, w = _table_inputs(grasps, approach_O)
    out = np.zeros(len(grasps), dtype=bool)
    if not len(idx):
        return out
    path = _labels_file(cache_dir, model, c, a, d, w, test)
    if not path.exists():
        raise MissingHoldTable(f"no hold table for {model.name} approached along {list(approach_O)} in {cache_dir}")
    with np.load(path) as z:
        out[idx] = z["held"]
    return out


def build_tables(items, cache_dir, test: HoldTest | None = None, workers: int = 1, executor: str = "local",
                 address: str | None = None, progress=None) -> list[dict]:
    """Builds the missing tables of items [(model, grasps, approach_O)] in cache_dir, every grasp of
    every table in one pool (core.jobs.map_jobs: local or Ray); where `test` shares (HoldTest's
    share_* fields), only each group's tested grasp (share_groups), the table recording which.
    A table is written as soon as its grasps are done, so an interrupted build keeps them and a
    rerun does the rest: Ctrl-C, SIGTERM or a failed job keeps each unfinished table's executed
    grasps beside it (partial_path; a rerun executes only the others, and the finished table is the
    same) and Ctrl-C or SIGTERM raises core.store.Interrupted saying how many tables are there.
    progress(done, total) counts executed grasps. Returns table_summaries, with `built` set for the
    tables this call wrote."""
    test = test or HoldTest()
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    jobs, pending, built = [], {}, set()
    for t, (model, grasps, approach_O) in enumerate(items):
        idx, c, a, d, w = _table_inputs(grasps, approach_O)
        path = table_path(cache_dir, model, grasps, approach_O, test)
        if path.exists() or not len(idx):
            continue
        rep, run = executions(c, a, test)  # sharing: the others take their labels when the table is written
        p = pending[t] = _pending(path, rep, run)
        if not p["left"]:  # an earlier build executed every grasp and stopped before writing the table
            _finish_table(p)
            built.add(t)
            continue
        todo = run[p["todo"]]
        jobs += _jobs(t, model, c[todo], a[todo], d[todo], w[todo])

    def kept():
        there = sum(s["exists"] for s in table_summaries(items, cache_dir, test))
        part = [p for t, p in pending.items() if t not in built and p["done"].any()]
        partly = (f", and {sum(int(p['done'].sum()) for p in part)} executed grasps of {len(part)} unfinished "
                  "tables beside them" if part else "")
        return (f"interrupted: {there} of {len(items)} hold tables are in {cache_dir} ({len(built)} built now{partly}); "
                "the same command builds the rest")

    _execute(pending, jobs, test, workers, executor, address, kept, progress, built=built)
    summaries = table_summaries(items, cache_dir, test)
    for t, s in enumerate(summaries):
        s["built"] = t in built
    return summaries


def partial_path(path: Path) -> Path:
    """Where build_tables (and hold_labels) keeps the executed grasps of the table at `path` when it
    stops before the table is finished (not a holds_*.npz: nothing reads it as a table)."""
    return path.with_name(path.name + ".partial")


def _write_partial(p: dict) -> None:
    from drake_grasp.core.jobs import write_files

    buf = io.BytesIO()
    np.savez(buf, held=p["held"], slip_m=p["slip"], done=p["done"])
    part = partial_path(p["path"])
    write_files(part.parent, {part.name: buf.getvalue()})


def _read_partial(path: Path, n: int) -> dict | None:
    """The executed grasps an interrupted build kept for the table at `path` (n executions), or None
    where there are none. The table's name is its inputs' hash, so a partial file of another length
    can only be damaged: it is named, and not used."""
    part = partial_path(path)
    if not part.exists():
        return None
    try:
        with np.load(part) as z:
            p = {"held": z["held"].astype(bool), "slip": z["slip_m"].astype(float), "done": z["done"].astype(bool)}
    except Exception as e:  # a damaged file: its grasps run again
        print(f"holds: {part} is not readable ({type(e).__name__}); its grasps run again", file=sys.stderr)
        return None
    if any(len(v) != n for v in p.values()):
        print(f"holds: {part} has {len(p['done'])} executions, not {n}; its grasps run again", file=sys.stderr)
        return None
    return p


def _finish_table(p: dict) -> None:
    """Writes a table whose executions are all done, and drops its partial file."""
    if p["rep"] is None:
        _write_labels(p["path"], p["held"], p["slip"])
    else:  # every grasp gets its group's tested grasp's label; `tested` says which ran
        at = np.searchsorted(p["run"], p["rep"])
        _write_labels(p["path"], p["held"][at], p["slip"][at], tested=p["rep"] == np.arange(len(p["rep"])))
    partial_path(p["path"]).unlink(missing_ok=True)


def table_summaries(items, cache_dir, test: HoldTest | None = None) -> list[dict]:
    """One summary per item [(model, grasps, approach_O)]: object, approach_O, candidates, file,
    exists (a table with no candidates needs no file and counts as there), and of an existing
    table held and unsolved (diverged at both time steps; a shared label counts each grasp that
    takes it); where the test shares, `tested` (the grasps executed)."""
    test = test or HoldTest()
    out = []
    for model, grasps, approach_O in items:
        n = len(candidates(grasps, approach_O))
        path = table_path(cache_dir, model, grasps, approach_O, test)
        s = {"object": model.name, "approach_O": [float(x) for x in approach_O], "candidates": int(n),
             "file": path.name, "exists": bool(path.exists() or not n), "held": 0, "unsolved": 0}
        if test.shares:
            s["tested"] = 0
        if path.exists():
            with np.load(path) as z:
                s["held"], s["unsolved"] = int(z["held"].sum()), int(np.isnan(z["slip_m"]).sum())
                if "tested" in z.files:
                    s["tested"] = int(z["tested"].sum())
        out.append(s)
    return out
