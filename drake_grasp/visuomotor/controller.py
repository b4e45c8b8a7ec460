"""The closed-loop visuomotor controller (the poster's algorithm) as a Drake system.

    1  camera placed above the objects
    2  while the object is farther than the stop distance (12 cm) from the camera:
    3      acquire a depth image
    4      the policy chooses a hand-frame offset (x, y, θ) toward a grasp (policies.py)
    5      move the hand toward it (gain, at most max_step_xy / max_step_theta per iteration)
    6      and a fixed step down in z (the start distance spread over 80 % of the iterations)
    7  execute a fixed grasp motion: straight down to grasp_depth below the object top seen in the
       last image (but the TCP min_tcp_z above the table seen in it), the fingers pre-shaped to
       what that image shows under the TCP, close at close_speed, lift lift_height, hold

reads  depth_image (64x64 ImageDepth32F); true_hand (the plant's TCP pose) and true_grasps, only for
       a policy that asks for the truth (the oracle) or an observer
writes X_WE_desired (TCP target for the differential IK), gripper_position (1), phase (1), status
       (ControllerState)

Everything that changes during a trial lives in the Context: the phase machine (ControllerState),
the policy's memory (its committed goal), and two random streams as numpy bit-generator states,
the trial's stream (shared in this order with the scene draw before and the scenario's push of an
object during the trial) and the motion noise's. The controller keeps a *believed* hand pose: the
integral of its own commands; with motion noise every step is executed with an error it cannot
measure, as a real arm's kinematic error, seen only through the camera.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from drake_grasp.core import assets
from drake_grasp.core.antipodal import FINGER_WIDTH
from drake_grasp.core.camera import CameraModel
from drake_grasp.core.pointcloud import HALF_OPEN, PAD_HALF_HEIGHT, depth_to_world
from drake_grasp.visuomotor.config import ControllerConfig, MotionNoise
from drake_grasp.visuomotor.cost import TrueGrasps, compose, hand_pose_of
from drake_grasp.visuomotor.dataset import hand_camera_pose, hand_rotation
from drake_grasp.visuomotor.policies import Observation, Policy
from drake_grasp.visuomotor.station import CAMERA_BEHIND_TCP, IMAGE_SIZE, VISUOMOTOR_CAMERA


class Phase(enum.IntEnum):
    APPROACH = 0
    DESCEND = 1
    CLOSE = 2
    LIFT = 3
    DONE = 4


@dataclass(frozen=True, eq=False)
class ControllerState:
    phase: Phase = Phase.APPROACH
    iteration: int = 0
    believed: np.ndarray = field(default_factory=lambda: np.zeros(4))  # x, y, θ, tcp z
    executed: np.ndarray = field(default_factory=lambda: np.zeros(4))  # the target sent to the arm
    z_step: float | None = None
    last_distance: float = float("inf")
    phase_start: float = 0.0
    descend_from: float = 0.0
    descend_to: float = 0.0
    gripper: float = assets.GRIPPER_MAX_Q
    close_from: float = assets.GRIPPER_MAX_Q  # the opening the close started from
    close_start: float = 0.0
    stop_reason: str = ""


def generator_of(state: dict) -> np.random.Generator:
    """A numpy Generator continuing the stream whose bit-generator state is `state`."""
    g = np.random.Generator(getattr(np.random, state["bit_generator"])())
    g.bit_generator.state = state
    return g


def table_distance(depth: np.ndarray, expected: float, config: ControllerConfig = ControllerConfig()) -> float:
    """Distance to the table in a downward image, `expected` where the believed hand pose puts it:
    the far end (table_percentile) of the depths within table_band_m of `expected` (the believed
    pose drifts under motion noise, by centimetres over an approach, but less than that; low objects
    in the band lie above the table, and the far end is the table). `expected` when too little of the
    image lies in the band (the view covered by an object)."""
    d = np.asarray(depth, dtype=float)
    d = d[np.isfinite(d) & (d > 0)]
    band = d[np.abs(d - expected) <= config.table_band_m]
    if not len(d) or len(band) < config.table_min_fraction * len(d):
        return float(expected)
    return float(np.percentile(band, config.table_percentile))


def object_distance(depth: np.ndarray, window: int = ControllerConfig.central_window_px) -> float:
    """Distance to the nearest surface in the image centre (5th percentile of valid depths)."""
    c = IMAGE_SIZE // 2
    d = np.asarray(depth, dtype=float)[c - window : c + window, c - window : c + window]
    d = d[np.isfinite(d) & (d > 0)]
    return float(np.percentile(d, 5)) if len(d) else float("inf")


_CAMERA = CameraModel.from_config(VISUOMOTOR_CAMERA)


def points_above_table(depth, hand, table: float) -> np.ndarray:
    """The image's points (world, in the believed frame of hand (x, y, θ, tcp z)) more than 5 mm
    above the table."""
    pts = depth_to_world(depth, _CAMERA, hand_camera_pose(hand[:3], hand[3]))
    return pts[pts[:, 2] > table + 0.005]


def _closing_axis_coordinates(P: np.ndarray, pose) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) in hand pose (x, y, θ)'s axes: along the closing axis (θ) and across it."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = P[:, 0] - pose[0], P[:, 1] - pose[1]
    return dx * c + dy * s, dy * c - dx * s


def preshape_half_open(points_W, pose, tcp_z: float, clear: float = 0.008, join: float = 0.005,
                       centre: float = 0.01, min_half: float = 0.012) -> float:
    """The gripper's half-opening for the descent at hand pose (x, y, θ) to TCP height `tcp_z`:
    the extent along the closing axis of the surface under the TCP (the points in the fingers'
    slab standing above the fingertips at the end of the descent, starting within `centre` of the
    TCP axis and joined while less than `join` apart) plus `clear`, in [min_half, GRIPPER_MAX_Q];
    GRIPPER_MAX_Q where nothing stands under the TCP. The true grasps are those whose fingers are
    clear opened 3 to 12 mm past the object, not 45 mm from the axis: a fully open finger comes
    down on a neighbour that the true grasp leaves room for."""
    P = np.asarray(points_W, dtype=float).reshape(-1, 3)
    u, t = _closing_axis_coordinates(P, pose)
    slab = (np.abs(t) < FINGER_WIDTH / 2 + 0.002) & (np.abs(u) < HALF_OPEN + 0.02)
    ends = _run_ends(u[slab & (P[:, 2] > tcp_z - PAD_HALF_HEIGHT)], centre, join)
    if ends is None:
        return float(HALF_OPEN)
    return float(np.clip(max(ends) + clear, min_half, HALF_OPEN))


def _run_ends(u: np.ndarray, centre: float, join: float) -> tuple[float, float] | None:
    """How far the run of positions `u` that starts within `centre` of 0, joined while less than
    `join` apart, goes on each side: (towards -, towards +), as distances from 0; None if nothing
    is within `centre` of 0."""
    if not np.any(np.abs(u) < centre):
        return None
    ends = []
    for side in (-1.0, 1.0):
        v = np.sort(side * u[side * u > -centre])
        e = v[0]
        for x in v[1:]:
            if x - e > join:
                break
            e = x
        ends.append(float(e))
    return ends[0], ends[1]


def _depth_of(image) -> np.ndarray:
    return image.data[:, :, 0]


class VisuomotorController(LeafSystem):
    """The approach by `policy` from hand pose `start` (x, y, θ, tcp z), then the grasp motion.
    `stream`: the bit-generator state the trial's random stream continues from (the policies draw
    from it); `seed`: the motion noise's stream; `observe(obs)`, if given, sees every Observation
    before the policy does (data collection, analysis)."""

    def __init__(self, policy: Policy, start: np.ndarray, config: ControllerConfig = ControllerConfig(),
                 iterations: int = 75, motion_noise: MotionNoise | None = None, seed: int = 0,
                 stream: dict | None = None, observe=None):
        super().__init__()
        config.validate()
        self._policy, self._config, self._iterations = policy, config, int(iterations)
        self._noise, self._observe = motion_noise, observe
        self._wants_truth = bool(policy.needs_truth or observe is not None)
        start = np.array(start, dtype=float)
        self._state = self.DeclareAbstractState(AbstractValue.Make(ControllerState(believed=start, executed=start)))
        self._memory = self.DeclareAbstractState(AbstractValue.Make(policy.initial_state()))
        self._stream = self.DeclareAbstractState(AbstractValue.Make(
            dict(stream or np.random.default_rng([seed, 11]).bit_generator.state)))
        self._noise_stream = self.DeclareAbstractState(AbstractValue.Make(
            np.random.default_rng([seed, 7]).bit_generator.state))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(IMAGE_SIZE, IMAGE_SIZE)))
        self._true_hand = self.DeclareAbstractInputPort("true_hand", AbstractValue.Make(RigidTransform()))
        self._true_grasps = self.DeclareAbstractInputPort("true_grasps", AbstractValue.Make(TrueGrasps.empty()))
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort("X_WE_desired", lambda: AbstractValue.Make(RigidTransform()), self._calc_pose,
                                       prerequisites_of_calc=ticket)
        # the close ramps with time between updates
        self.DeclareVectorOutputPort("gripper_position", 1, self._calc_gripper,
                                     prerequisites_of_calc=ticket | {self.time_ticket()})
        self.DeclareVectorOutputPort("phase", 1, self._calc_phase, prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(ControllerState()), self._calc_status,
                                       prerequisites_of_calc=ticket)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period_s, 0.0, self._update)
        self._handlers = {Phase.APPROACH: self._approach, Phase.DESCEND: self._descend, Phase.CLOSE: self._close,
                          Phase.LIFT: self._lift, Phase.DONE: lambda context, s, state: s}

    # ---- the Context's parts ----
    @property
    def stream_index(self):
        """The abstract state holding the trial's random stream (bit-generator state)."""
        return self._stream

    def status(self, context) -> ControllerState:
        return context.get_abstract_state(self._state).get_value()

    def _update(self, context, state):
        s = self.status(context)
        new = self._handlers[s.phase](context, s, state)
        state.get_mutable_abstract_state(self._state).set_value(new)

    # ---- one handler per phase: (context, state now, mutable State) -> the new ControllerState ----
    def _approach(self, context, s: ControllerState, state) -> ControllerState:
        c = self._config
        depth = _depth_of(self._depth.Eval(context))
        dist = object_distance(depth, c.central_window_px)
        s = replace(s, last_distance=dist)
        if s.z_step is None:
            # spread the descent over most of the iterations: the approach ends on distance, with a
            # margin for the arm's lag and the noise
            z_step = (max(dist - c.stop_distance_m, 0.0) / max(c.descent_fraction * self._iterations, 1)
                      if np.isfinite(dist) else 0.0)
            s = replace(s, z_step=z_step)
        if dist <= c.stop_distance_m or s.iteration >= self._iterations:
            return self._stop(depth, s, dist, context.get_time())
        off = self._choose(context, state, depth, s, dist)
        step = c.gain * off
        n = np.hypot(step[0], step[1])
        if n > c.max_step_xy_m:
            step[:2] *= c.max_step_xy_m / n
        step[2] = float(np.clip(step[2], -c.max_step_theta_rad, c.max_step_theta_rad))
        dz = -min(s.z_step, max(dist - c.stop_distance_m, 0.0))
        believed = np.array([*compose(s.believed[:3], step[None], wrap=False)[0], s.believed[3] + dz])
        ex_step, ex_dz = step, dz
        if self._noise is not None:
            rng = generator_of(context.get_abstract_state(self._noise_stream).get_value())
            ex_step, ex_dz = self._noise.perturb(rng, step, dz)
            state.get_mutable_abstract_state(self._noise_stream).set_value(rng.bit_generator.state)
        executed = np.array([*compose(s.executed[:3], ex_step[None], wrap=False)[0], s.executed[3] + ex_dz])
        return replace(s, believed=believed, executed=executed, iteration=s.iteration + 1)

    def _choose(self, context, state, depth, s: ControllerState, dist: float) -> np.ndarray:
        """The policy's offset for this image; its memory and the stream it drew from go back into
        the Context."""
        actual = poses = None
        if self._wants_truth:
            X = self._true_hand.Eval(context)
            actual = np.array([*hand_pose_of(X.rotation().matrix(), X.translation()), X.translation()[2]])
            poses = self._true_grasps.Eval(context).poses
        obs = Observation(depth, s.believed.copy(), s.iteration, dist, self._config.stop_distance_m, actual, poses)
        if self._observe is not None:
            self._observe(obs)
        rng = generator_of(context.get_abstract_state(self._stream).get_value())
        off, memory = self._policy.choose(obs, context.get_abstract_state(self._memory).get_value(), rng)
        state.get_mutable_abstract_state(self._memory).set_value(memory)
        state.get_mutable_abstract_state(self._stream).set_value(rng.bit_generator.state)
        return np.asarray(off, dtype=float)

    def _stop(self, depth, s: ControllerState, dist: float, t: float) -> ControllerState:
        """The approach ends: the grasp motion's targets from the last image."""
        c = self._config
        # the grasp height from the surface right under the TCP axis (a neighbour in the wider
        # window may stand taller)
        near = object_distance(depth, c.grasp_window_px)
        near = near if np.isfinite(near) else dist
        cam_z = s.believed[3] + CAMERA_BEHIND_TCP
        top = cam_z - near if np.isfinite(near) else 0.0
        # the table's height from the same image: with motion noise the believed height drifts
        # (centimetres over an approach), and a clearance counted from where the believed pose puts
        # the table would stop the fingers above a low object
        table = cam_z - table_distance(depth, cam_z, c)  # the table is at z = 0 in the world
        descend_to = max(top - c.grasp_depth_m, table + c.min_tcp_z_m)
        gripper = s.gripper
        if c.preshape == "adaptive":
            pts = points_above_table(depth, s.believed, table)
            gripper = preshape_half_open(pts, s.believed[:3].copy(), descend_to)
        elif c.preshape == "fixed":
            gripper = float(c.preshape_fixed_m)
        return replace(s, stop_reason="distance" if dist <= c.stop_distance_m else "iterations",
                       phase=Phase.DESCEND, phase_start=t, descend_from=s.believed[3], descend_to=descend_to,
                       gripper=gripper)

    def _descend(self, context, s: ControllerState, state) -> ControllerState:
        t = context.get_time()
        a = min((t - s.phase_start) / self._config.descend_s, 1.0)
        s = self._to_height(s, s.descend_from + a * (s.descend_to - s.descend_from))
        if a >= 1.0:
            return replace(s, close_from=s.gripper, close_start=t, phase=Phase.CLOSE, phase_start=t, gripper=0.0)
        return s

    def _close(self, context, s: ControllerState, state) -> ControllerState:
        t = context.get_time()
        if t - s.phase_start >= self._config.close_s:
            return replace(s, phase=Phase.LIFT, phase_start=t, descend_from=s.believed[3])
        return s

    def _lift(self, context, s: ControllerState, state) -> ControllerState:
        c, t = self._config, context.get_time()
        a = min((t - s.phase_start) / c.lift_s, 1.0)
        s = self._to_height(s, s.descend_from + a * c.lift_height_m)
        if t - s.phase_start >= c.lift_s + c.hold_s:
            return replace(s, phase=Phase.DONE)
        return s

    @staticmethod
    def _to_height(s: ControllerState, z_believed: float) -> ControllerState:
        """The hand to believed TCP height z (the executed target moves by the same amount)."""
        executed, believed = s.executed.copy(), s.believed.copy()
        executed[3] += z_believed - s.believed[3]
        believed[3] = z_believed
        return replace(s, executed=executed, believed=believed)

    # ---- outputs ----
    def _calc_pose(self, context, output):
        e = self.status(context).executed
        output.set_value(RigidTransform(hand_rotation(e[2]), [e[0], e[1], e[3]]))

    def _calc_gripper(self, context, output: BasicVector):
        s = self.status(context)
        q, speed = s.gripper, self._config.close_speed_m_s
        if speed and s.phase >= Phase.CLOSE:  # the command ramps shut (evaluated at every plant step)
            q = max(s.gripper, s.close_from - speed * (context.get_time() - s.close_start))
        output.SetFromVector([q])

    def _calc_phase(self, context, output: BasicVector):
        output.SetFromVector([float(self.status(context).phase)])

    def _calc_status(self, context, output):
        output.set_value(self.status(context))
