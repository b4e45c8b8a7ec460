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

    def duration(self) -> float:
        return self.close_s + self.settle_s + self.lift_s + self.sweep_s + self.settle_s

    def as_config(self) -> dict:
        return asdict(self)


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

    def __init__(self, model, test: HoldTest | None = None):
        self.model, self.test = model, test or HoldTest()
        b = DiagramBuilder()
        plant, _sg = AddMultibodyPlant(default_plant_config(), b)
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


# ---- many grasps: parallel, cached ---------------------------------------------------------------
CHUNK = 16  # grasps per job
_SCENE = {}


def _init_scene(model, test: HoldTest) -> None:
    _SCENE["scene"] = HoldScene(model, test)


def _run_chunk(job):
    start, center, axis, approach, width = job
    scene = _SCENE["scene"]
    rs = [scene.run(c, a, d, w) for c, a, d, w in zip(center, axis, approach, width)]
    return start, np.array([r.held for r in rs]), np.array([r.slip_m for r in rs])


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
    call with the same inputs (a changed object, gripper, test or grasp set is a new file).
    progress(done, total) is called as chunks finish."""
    test = test or HoldTest()
    center, axis = np.atleast_2d(np.asarray(center, float)), np.atleast_2d(np.asarray(axis, float))
    n = len(center)
    approach = np.broadcast_to(np.asarray(approach, float), (n, 3)).copy()
    width = np.broadcast_to(np.asarray(width, float), (n,)).copy()
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"holds_{labels_key(model, center, axis, approach, width, test)[:24]}.npz"
        if path.exists():
            with np.load(path) as z:
                return {"held": z["held"], "slip_m": z["slip_m"]}
    held, slip = np.zeros(n, dtype=bool), np.zeros(n)
    jobs = [(s, center[s:s + CHUNK], axis[s:s + CHUNK], approach[s:s + CHUNK], width[s:s + CHUNK])
            for s in range(0, n, CHUNK)]
    if workers <= 1 and executor == "local":
        _init_scene(model, test)
        results = map(_run_chunk, jobs)
    else:
        from drake_grasp.core.jobs import map_jobs

        results = map_jobs(_run_chunk, jobs, workers, init=_init_scene, initargs=(model, test), executor=executor,
                           address=address)
    done = 0
    for start, h, s in results:
        held[start:start + len(h)], slip[start:start + len(s)] = h, s
        done += len(h)
        if progress:
            progress(done, n)
    if path is not None:
        from drake_grasp.core.jobs import write_files

        buf = io.BytesIO()
        np.savez(buf, held=held, slip_m=slip)
        write_files(path.parent, {path.name: buf.getvalue()})
    return {"held": held, "slip_m": slip}
