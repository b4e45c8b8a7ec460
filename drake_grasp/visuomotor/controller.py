"""The closed-loop visuomotor controller (the poster's algorithm) and its one-shot baselines.

    1  camera placed above the objects
    2  while the object is farther than STOP_DISTANCE (12 cm) from the camera:
    3      acquire a depth image
    4      sample offsets (x, y, θ) near the image centre
    5      select the one of minimum (predicted) cost, committed to: a new goal must be predicted
           cheaper than the old one by SWITCH_MARGIN, and none is taken near the stop
    6      move the hand toward it (at most MAX_STEP_XY / MAX_STEP_THETA per iteration)
    7      and a fixed step down in z (the start distance spread over 80 % of the iterations)
    8  execute a fixed grasp motion: straight down to GRASP_DEPTH below the object top seen in the
       last image (but the TCP MIN_TCP_Z above the table seen in it), the fingers opened a little
       past what that image shows under the TCP (PRESHAPE_HALF_OPEN), close at CLOSE_SPEED, lift
       LIFT_HEIGHT
    9  judge (physics: the object is lifted and touches both fingers) and measure the final hand
       pose's distance to the closest true grasp (simulation ground truth)

The controller keeps a *believed* hand pose: the integral of its own commands. With motion noise
every commanded step is executed with an error (MotionNoise) the controller cannot measure, as a
real arm's kinematic error; the closed loop sees it only through the camera. The network
methods average each prediction over the image's four symmetric views
(`CostToGoNet.predictor(symmetric=True, spread=VIEW_SPREAD)`; a spread > 0 adds that many
standard deviations of the four, a pessimistic cost where they disagree). Policies:

    ctr       the cost network over sampled offsets, every iteration (committed goal)
    reg       the cost network once, on the first image, over a dense sample; then open loop
    reg+ctr   reg for the first half of the iterations, then ctr
    gpd       a one-shot point-cloud antipodal detector on the first image; then open loop
    oracle    the true cost-to-go (tests: the loop itself reaches a true grasp)
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from drake_grasp.core import assets
from drake_grasp.visuomotor.dataset import hand_rotation, offset_box
from drake_grasp.visuomotor.cost import compose, relative, wrap_half_turn
from drake_grasp.visuomotor.station import CAMERA_BEHIND_TCP, IMAGE_SIZE

STOP_DISTANCE = 0.12
MAX_STEP_XY = 0.01
MAX_STEP_THETA = math.radians(10)
GAIN = 0.2
GRASP_DEPTH = 0.02  # pads' centre below the top of the object seen last
MIN_TCP_Z = 0.017  # fingertips (15 mm beyond the TCP) stay clear of the table (TCP this high above it)
# the table seen in the last image: the far end (TABLE_PERCENTILE) of the depths within TABLE_BAND_M
# of where the believed pose puts the table, if at least TABLE_MIN_FRACTION of the image is there
TABLE_BAND_M, TABLE_PERCENTILE, TABLE_MIN_FRACTION = 0.03, 90, 0.05
LIFT_HEIGHT = 0.10
PERIOD = 0.1  # one control iteration per 0.1 s of simulated time
DESCEND_S, CLOSE_S, LIFT_S, HOLD_S = 1.0, 0.8, 1.0, 0.5
CENTRAL_WINDOW = 12  # half-size (px) of the window whose near surface is "the object distance"
GRASP_WINDOW = 4  # half-size (px) of the window under the TCP axis that sets the grasp height
SAMPLES = 256  # offsets sampled per iteration (ctr)
ONE_SHOT_SAMPLES = 4096  # offsets sampled once (reg)
GOAL_SAMPLES = 32  # offsets sampled about the committed goal (ctr)
LATE_SWITCH = 0.06  # m: closer than STOP_DISTANCE + this, the committed goal is only refined
SWITCH_MARGIN = 0.01  # m: predicted cost a new goal must save to replace the committed one
TURN_COST = 0.01  # m/rad added to an offset's cost for its yaw (a fifth of the metric's 0.05 m/rad)
# the network's cost: mean + VIEW_SPREAD standard deviations over the symmetric views. 0: the mean.
# Static clutter, ctr, the same 100 scenes: 90 successes at 1.0 with the shipped weights (92 at 0,
# controller version 1); 91 at 0, 93 at 1.0 and 93 at 2.0 with models/costtogo_dagger1.pt: no gain
# beyond the noise of 100 trials
VIEW_SPREAD = 0.0
# several networks (`--weights A B`, and the default pair): how their predictions combine. "max":
# an offset is as cheap as the most pessimistic network finds it; "mean". Networks trained on
# different labels fail on different scenes: static clutter, ctr, 400 scenes, models/costtogo.pt
# alone 376 and models/costtogo_m2.pt alone 376 (4 failures in common), the pair by "max" 383.
# A third network in the max (models/costtogo_307k.pt), clutter with noise, the same 400 scenes:
# 363 against the pair's 371 (17 won, 25 lost), so the default stays the pair. Replayed on the
# pair's 29 failures alone a third network "held" 17-21 of them (307k, gate, dagger1): a changed
# approach re-rolls a fragile trial, so a failures-only replay of an approach change says nothing
ENSEMBLE = "max"
# the geometric veto of the network methods: an offset whose fixed grasp motion the current image
# shows blocked (a finger coming down on something, or nothing between the pads:
# `grasp_clearance`) costs VETO_COST more than the network predicts. 0: off. Measured with the
# shipped weights, static clutter, ctr, the same 100 scenes: 91 successes at 0.02 (mean final
# distance 1.39 cm), 91 at 0 (1.51 cm): it turned 6 failures into successes (grasps on gaps that
# close on nothing) and 6 others into failures (the hand 2-3 cm off an object whose edge lies
# between the pads, or pads set too high by a taller neighbour), so it is off
VETO_COST = 0.0
# the stop check of the closed loop (network methods): at the stop, if the last image shows the
# grasp motion at the hand blocked or nothing between the pads (`grasp_clearance`; the usual
# failure in clutter is the gripper closing on nothing, on a gap or an edge between objects), the
# loop goes on at that height for up to STOP_CHECKS more iterations with the veto at STOP_VETO
# and goal switching allowed, and grasps once the pose is clear. 0: off. Measured at 10 with the
# shipped weights, static clutter, ctr, the same 100 scenes: 92 successes against 91 at 0 (3 won,
# 2 lost; 21 trials put off their stop, 5 of them failed: the goals found then were on gaps or
# edges too), within the noise of 100 trials, so it is off
STOP_CHECKS = 0
STOP_VETO = 0.05
# the gripper's half-opening during the grasp motion's descent: None: fully open (GRIPPER_MAX_Q);
# a number: that; "adaptive": `preshape_half_open` of the last image (the true grasps leave room
# for fingers opened 3-12 mm past the object, the open gripper puts them 45 mm from the axis).
# Measured with the shipped weights on the same 100 scenes, ctr: static clutter 91 adaptive, 91
# fully open (the same 9 failures: goals 1.9-8 cm from any true grasp, where the opening does not
# matter); clutter with noise 86 and 86 (2 won, 2 lost); a fixed 0.035 lost 3 in static clutter
# (88: wide objects). Over all 400 static-clutter scenes (controller version 2), adaptive: 371
# (92.8 % [89.8, 94.9]) against 365 fully open, 9 won (8 of them failures whose hand had stopped
# 0.8-2.1 cm from a true grasp) and 3 lost. On since controller version 3, with CLOSE_SPEED
# (campaign configs record it when set)
PRESHAPE_HALF_OPEN = "adaptive"
# how fast each finger closes (m/s): the gripper command goes from the pre-shape to shut at this
# speed (the jaw at 150 mm/s, the top of a Robotiq 2F-85's 20-150 mm/s); None: a step, as before
# controller version 3 (the fingers' PD then slams them in at up to GRIPPER_FORCE_LIMIT / (kd +
# damping), 0.7 m/s). Replayed on the 35 failed static-clutter scenes of version 2 (the approach
# is the same: only the close differs), a step shoved objects 1-2 cm off the centre line out of the
# jaw or set them turning out during the lift; ramped at 0.075, 13 of the 35 were held (0.04: the
# same 13, but the close outlasts CLOSE_S on narrow objects). A stronger grip instead (40 N a
# finger, the step kept) held 7 of the 35 and lost 4 that 15 N had held, over the 400: 368 against
# 365; 100 N held none more of the 35; 40 N ramped 12 of them, and lost one of the 4 (15 N
# ramped held all 4), so the grip stays at 15 N. Replay: `benchmarks/visuomotor_close.py`
CLOSE_SPEED = 0.075
# the grasp motion's phases whose TCP target moves continuously, evaluated at every plant step
# ("descend": linear; "lift": a smoothstep), instead of jumping once per PERIOD (the lift's 10 cm in
# 1 cm steps, each tracked at the differential IK's 0.5 m/s limit, jolts the held object ten times).
# (): off (controller version 3). Replayed on the 29 failed scenes of the pair's clutter-with-noise
# campaign (results/visuomotor_ens; only the grasp motion differs): ("lift",) held 2 of them
# (both drops), ("descend", "lift") 3 (one drop, two closes on nothing); the other failures keep
# their kind or shift between drop, close on nothing and two lifted. Over all 400 scenes of that
# row, ("descend", "lift"): 370 against 371 (those 3 won, 4 lost), so off. Campaign configs record
# it when set.
SMOOTH_PHASES: tuple[str, ...] = ()
# the stop's centring (m; 0: off): at the stop of a closed loop (ctr, reg+ctr; the one-shot methods
# stay open-loop), the hand moves to the middle of the surface the last image shows under the TCP,
# along the closing axis and across it (`centring_shift`), by up to this much on each axis, before
# the grasp motion's descent. The network's goal is where the loop converges, and of the drops in
# clutter with noise, 5 of 11 had stopped 1.4-2.1 cm across a round object's centre, where the
# pads meet its flanks and squeeze it out. Measured at 0.015 with the pair costtogo.pt + costtogo_m2.pt,
# clutter with noise, the same 400 scenes as results/visuomotor_ens (only the grasp motion
# differs): 373 successes against 371 (10 won, 8 lost: the shift is a few millimetres, mean 4.6
# across and 4.5 along, and most failures stop 2.5-7.5 cm from any true grasp, where it cannot
# help), within the noise of 400 trials, so it is off. Campaign configs record it when set.
STOP_CENTRING = 0.0
# the fingers' footprints at the descent (m of clearance; None: off): the descent stops where both
# fingers, opened to the pre-shape, are this far above the highest surface the last image shows
# under them (`finger_clear_tcp_z`), instead of going to GRASP_DEPTH below the top under the TCP
# whatever stands beside it. The true grasps are those whose fingers are clear with the TCP at most
# 12 mm short of the contact centre (`grasping.antipodal.TCP_SHIFTS`); a descent to GRASP_DEPTH
# puts a finger onto what stands beside the object (the drill lying on its side, gripped across
# its battery: the finger beside it lands on the handle, shoves the drill and grips only the
# battery's top, which slips in the lift). Replayed at 0.003 on the 9 failed drill scenes of
# results/visuomotor_m2h (single, no noise; only the grasp motion differs): none held, all 9
# still dropped in the lift. By the geometry, a finger clear of the handle leaves the pads at most
# the battery's top 12 mm (the handle's top is that far below the battery's), with the drill's
# centre of mass 6.5 cm out along the closing axis (in the handle) and 2-3.4 cm across it. Those
# "true" grasps do not hold whatever the descent (the ground truth checks the fingers' clearance,
# not the hold), so it is off. Campaign configs record it when set.
FINGER_CLEARANCE: float | None = None


# the version of the grasp motion and its stop, recorded in every visuomotor campaign's config:
# 2: the fingers' clearance above the table measured in the last image (version 1 counted it from
#    the believed pose, which drifts under motion noise)
# 3: the fingers close at CLOSE_SPEED instead of a step, from the adaptive pre-shape
#    (PRESHAPE_HALF_OPEN) instead of fully open
CONTROLLER_VERSION = 3


class Phase(enum.IntEnum):
    APPROACH = 0
    DESCEND = 1
    CLOSE = 2
    LIFT = 3
    DONE = 4


@dataclass
class MotionNoise:
    """Error of each executed step: translation scaled by (1 + N(0, scale)) per axis plus N(0, xy_m);
    z gets N(0, z_m); yaw N(0, theta_rad)."""

    scale: float = 0.25
    xy_m: float = 0.002
    z_m: float = 0.001
    theta_rad: float = math.radians(2.0)

    def perturb(self, rng, step: np.ndarray, dz: float) -> tuple[np.ndarray, float]:
        s = np.array(step, dtype=float)
        s[:2] = s[:2] * (1 + rng.normal(0, self.scale, 2)) + rng.normal(0, self.xy_m, 2)
        s[2] = s[2] + rng.normal(0, self.theta_rad)
        return s, dz + rng.normal(0, self.z_m)


def table_distance(depth: np.ndarray, expected: float) -> float:
    """Distance to the table in a downward image, `expected` where the believed hand pose puts it:
    the far end (TABLE_PERCENTILE) of the depths within TABLE_BAND_M of `expected` (the believed pose
    drifts under motion noise, by centimetres over an approach, but less than that; low objects in
    the band lie above the table, and the far end is the table). `expected` when too little of the
    image lies in the band (the view covered by an object)."""
    d = np.asarray(depth, dtype=float)
    d = d[np.isfinite(d) & (d > 0)]
    band = d[np.abs(d - expected) <= TABLE_BAND_M]
    if not len(d) or len(band) < TABLE_MIN_FRACTION * len(d):
        return float(expected)
    return float(np.percentile(band, TABLE_PERCENTILE))


def object_distance(depth: np.ndarray, window: int = CENTRAL_WINDOW) -> float:
    """Distance to the nearest surface in the image centre (5th percentile of valid depths)."""
    c = IMAGE_SIZE // 2
    d = np.asarray(depth, dtype=float)[c - window : c + window, c - window : c + window]
    d = d[np.isfinite(d) & (d > 0)]
    return float(np.percentile(d, 5)) if len(d) else float("inf")


# ---- policies: (depth, believed hand (x, y, θ, tcp z), iteration) -> hand-frame offset to go toward ----
def refine(cost_fn, o: np.ndarray, rng, keep: int = 8, around: int = 16) -> np.ndarray:
    """Coarse to fine: the `keep` best of the offsets `o`, `around` more about each (5 mm, 5 deg),
    and the best of all. One batched cost evaluation per stage."""
    lo, hi = offset_box()
    c = cost_fn(o)
    best = o[np.argsort(c)[:keep]]
    near = np.repeat(best, around, axis=0) + rng.normal(0, 1, (keep * around, 3)) * [0.005, 0.005, math.radians(5)]
    near = np.clip(near, lo, hi)
    allo = np.vstack([o, near])
    return allo[int(np.argmin(np.concatenate([c, cost_fn(near)])))]


class CommittedPolicy:
    """The closed loop's choice: the minimum cost over offsets sampled in the action box, committed
    to. The chosen pose (the goal, kept in the believed world frame) is re-found in every new image
    among offsets near it; the loop switches to the best pose of the whole box only when that costs
    less by more than `switch_margin`, and not at all near the stop. Without the commitment, two
    grasps of near-equal cost on two neighbouring objects win in turn and the proportional steps
    toward them average out between the objects (clutter); a goal whose object has moved away costs
    more in the new image and is given up. `cost_fn(depth, hand)` returns the cost of offsets."""

    closed_loop = True  # it looks until the stop (the stop's centring may correct its pose: STOP_CENTRING)

    def __init__(self, rng, samples: int = SAMPLES, switch_margin: float = SWITCH_MARGIN):
        self.rng, self.samples, self.switch_margin = rng, samples, switch_margin
        self.goal = None  # world (x, y, θ)
        self.insist = False  # set by the stop check: switching goals is allowed again near the stop

    def cost_fn(self, depth, hand):
        raise NotImplementedError

    def __call__(self, depth, hand, iteration):
        lo, hi = offset_box()
        o = self.rng.uniform(lo, hi, (self.samples, 3))
        o[0] = 0.0  # staying put is always a candidate
        raw = self.cost_fn(depth, hand)
        # turning costs a little: where the cost hardly depends on the yaw (a standing cylinder,
        # a sphere) the least turn wins, instead of a yaw the network happens to prefer relative
        # to the view, which moves with the hand and would be chased round and round
        cost = lambda x: raw(x) + TURN_COST * np.abs(x[:, 2])
        best = refine(cost, o, self.rng)
        if self.goal is not None:
            g = relative(hand[:3], self.goal[None])[0]
            near = g + self.rng.normal(0, 1, (GOAL_SAMPLES, 3)) * [0.005, 0.005, math.radians(5)]
            near = np.clip(np.vstack([g[None], near]), lo, hi)
            c = cost(np.vstack([best[None], near]))
            # near the stop a switch could not be followed through: the goal is only refined then
            late = not self.insist and object_distance(depth) < STOP_DISTANCE + LATE_SWITCH
            if late or c[0] >= np.min(c[1:]) - self.switch_margin:
                best = near[int(np.argmin(c[1:]))]
        self.goal = compose(hand[:3], best[None])[0]
        return best


def _points_above_table(depth, hand, table: float) -> np.ndarray:
    """The last image's points (world, in the believed frame) more than 5 mm above the table."""
    from drake_grasp.visuomotor.dataset import hand_camera_pose
    from drake_grasp.core.pointcloud import depth_to_world

    pts = depth_to_world(depth, _camera(), hand_camera_pose(hand[:3], hand[3]))
    return pts[pts[:, 2] > table + 0.005]


def _closing_axis_coordinates(P: np.ndarray, pose) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) in hand pose (x, y, θ)'s axes: along the closing axis (θ) and across it (the
    hand's x, (-sin θ, cos θ), the offsets' x)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = P[:, 0] - pose[0], P[:, 1] - pose[1]
    return dx * c + dy * s, dy * c - dx * s


def preshape_half_open(points_W, pose, tcp_z: float, clear: float = 0.008, join: float = 0.005,
                       centre: float = 0.01, min_half: float = 0.012) -> float:
    """The gripper's half-opening for the descent at hand pose (x, y, θ) to TCP height `tcp_z`:
    the extent along the closing axis of the surface under the TCP (the points in the fingers'
    slab standing above the fingertips at the end of the descent, starting within `centre` of the
    TCP axis and joined while less than `join` apart) plus `clear`, in [min_half, GRIPPER_MAX_Q];
    GRIPPER_MAX_Q where nothing stands under the TCP. The true grasps are those whose fingers are
    clear opened 3 to 12 mm past the object (`grasping.antipodal`), not 45 mm from the axis: a
    fully open finger comes down on a neighbour that the true grasp leaves room for."""
    from drake_grasp.core.antipodal import FINGER_WIDTH
    from drake_grasp.core.pointcloud import HALF_OPEN, PAD_HALF_HEIGHT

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


def _middle(u: np.ndarray, centre: float, join: float, reach: float) -> float | None:
    """The middle of the run of `_run_ends`; None without one or where it goes on past `reach` on
    either side (no end in sight: a long object, or a neighbour joined)."""
    ends = _run_ends(u, centre, join)
    if ends is None or max(ends) >= reach:
        return None
    return 0.5 * (ends[1] - ends[0])


def centring_shift(points_W, pose, tcp_z: float, limit: float, centre: float = 0.01, join: float = 0.005,
                   strip: float = 0.005) -> np.ndarray:
    """The hand-frame offset (x across the closing axis, y along it, 0) that puts the TCP axis at the
    middle of the surface under it at hand pose (x, y, θ) for a descent to TCP height `tcp_z`: along
    the closing axis, the run of points in the fingers' slab standing above the fingertips (as
    `preshape_half_open`); across it, the run of those points in a strip of half-width `strip`
    about the closing axis. Each axis is centred only where its run ends within the gripper's
    half-opening on both sides (a longer run: a long object, or neighbours joined) and by at most
    `limit` (m)."""
    from drake_grasp.core.antipodal import FINGER_WIDTH
    from drake_grasp.core.pointcloud import HALF_OPEN, PAD_HALF_HEIGHT

    P = np.asarray(points_W, dtype=float).reshape(-1, 3)
    P = P[P[:, 2] > tcp_z - PAD_HALF_HEIGHT]
    u, t = _closing_axis_coordinates(P, pose)
    shift = np.zeros(3)
    along = _middle(u[np.abs(t) < FINGER_WIDTH / 2 + 0.002], centre, join, HALF_OPEN)
    if along is not None:
        shift[1] = np.clip(along, -limit, limit)
    across = _middle(t[np.abs(u - shift[1]) < strip], centre, join, HALF_OPEN)
    if across is not None:
        shift[0] = np.clip(across, -limit, limit)
    return shift


def finger_clear_tcp_z(points_W, pose, half_open: float, clear: float) -> float:
    """The lowest TCP height at hand pose (x, y, θ) at which both fingers, opened to `half_open`
    about the TCP axis, stand `clear` above every point under their footprints (each FINGER_WIDTH
    across the closing axis by FINGER_THICKNESS along it, outside the opening, 2 mm wider all
    round); -inf where nothing stands under them."""
    from drake_grasp.core.antipodal import FINGER_THICKNESS, FINGER_WIDTH, FINGERTIP_BEYOND_TCP

    P = np.asarray(points_W, dtype=float).reshape(-1, 3)
    u, t = _closing_axis_coordinates(P, pose)
    under = ((np.abs(t) < FINGER_WIDTH / 2 + 0.002) & (np.abs(u) > half_open - 0.002)
             & (np.abs(u) < half_open + FINGER_THICKNESS + 0.002))
    if not under.any():
        return -math.inf
    return float(P[under, 2].max()) + FINGERTIP_BEYOND_TCP + clear


def clearance_fn(depth, hand):
    """offsets (K, 3) -> (K,) bool: whether the grasp motion at the pose each leads to from the
    believed hand (x, y, θ, tcp z) is clear in this image (`grasp_clearance`, in the believed frame:
    a drift of the belief moves the cloud and the poses together)."""
    from drake_grasp.core.pointcloud import HALF_OPEN, grasp_clearance

    hand = np.asarray(hand, dtype=float)
    cam_z = hand[3] + CAMERA_BEHIND_TCP
    table = cam_z - table_distance(depth, cam_z)
    pts = _points_above_table(depth, hand, table)
    lo, hi = offset_box()
    reach = math.hypot(hi[0], hi[1]) + HALF_OPEN + 0.02
    pts = pts[np.hypot(pts[:, 0] - hand[0], pts[:, 1] - hand[1]) < reach]
    return lambda x: grasp_clearance(pts, compose(hand[:3], x), table, GRASP_DEPTH, MIN_TCP_Z)


_CAMERA = []


def _camera():
    if not _CAMERA:
        from drake_grasp.core.camera import CameraModel
        from drake_grasp.visuomotor.station import VISUOMOTOR_CAMERA

        _CAMERA.append(CameraModel.from_config(VISUOMOTOR_CAMERA))
    return _CAMERA[0]


def network_cost(model, depth, hand, veto: float | None = None):
    """The network methods' cost of offsets in this image: the prediction over the symmetric views
    (convolutions once per image) plus `veto` (None: VETO_COST, read when called, as campaign
    configs record it) where the image shows the grasp motion blocked."""
    raw = model.predictor(depth, symmetric=True, spread=VIEW_SPREAD)
    veto = VETO_COST if veto is None else veto
    if not veto:
        return raw
    clear = clearance_fn(depth, hand)
    return lambda x: raw(x) + veto * ~clear(x)


class NetworkPolicy(CommittedPolicy):
    """ctr: the cost network's prediction (averaged over the image's symmetric views), with the
    geometric veto if `veto` > 0."""

    def __init__(self, model, rng, samples: int = SAMPLES, switch_margin: float = SWITCH_MARGIN,
                 veto: float | None = None):
        super().__init__(rng, samples, switch_margin)
        self.model, self.veto = model, veto

    def cost_fn(self, depth, hand):
        return network_cost(self.model, depth, hand, self.veto)

    def insist_on_clearance(self) -> bool:
        """The stop check found the pose not clear: from now on the veto is STOP_VETO and the goal
        may switch. True: the policy can do this."""
        self.insist, self.veto = True, STOP_VETO
        return True


class OneShotPolicy:
    """Chooses a world hand pose once, from the first image, then goes there with no more vision."""

    closed_loop = False  # open loop: the stop's centring leaves its pose alone

    def __init__(self, choose):
        self.choose, self.goal = choose, None

    def __call__(self, depth, hand, iteration):
        if self.goal is None:
            self.goal = self.choose(depth, hand)
        return relative(hand[:3], self.goal[None])[0]


def network_one_shot(model, rng, samples: int = ONE_SHOT_SAMPLES, veto: float | None = None):
    def choose(depth, hand):
        lo, hi = offset_box()
        o = rng.uniform(lo, hi, (samples, 3))
        return compose(hand[:3], refine(network_cost(model, depth, hand, veto), o, rng)[None])[0]

    return choose


class SwitchPolicy:
    """`first` for the first `n` iterations, then `then`."""

    def __init__(self, first, then, n: int):
        self.first, self.then, self.n = first, then, n
        self.closed_loop = getattr(then, "closed_loop", False)

    def __call__(self, depth, hand, iteration):
        return (self.first if iteration < self.n else self.then)(depth, hand, iteration)

    def insist_on_clearance(self) -> bool:
        f = getattr(self.then, "insist_on_clearance", None)
        return bool(f and f())


class OraclePolicy(CommittedPolicy):
    """The true cost-to-go in place of the network, with the same commitment: `true_poses()` returns
    the scene's true grasps now; the offsets' costs are those of the poses they lead to from the
    *actual* hand pose `actual()` (a perfect cost oracle: a test of the loop itself)."""

    def __init__(self, true_poses, actual, rng, samples: int = SAMPLES, switch_margin: float = SWITCH_MARGIN):
        super().__init__(rng, samples, switch_margin)
        self.true_poses, self.actual = true_poses, actual

    def cost_fn(self, depth, hand):
        from drake_grasp.visuomotor.cost import cost_to_go

        actual, truth = self.actual(), self.true_poses()
        return lambda x: cost_to_go(compose(actual, x), truth)


@dataclass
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
    hands: list = field(default_factory=list)  # believed hand per iteration
    final_executed: np.ndarray | None = None
    stop_reason: str = ""
    stop_checks: int = 0  # stops put off by the stop check (STOP_CHECKS)
    centring: np.ndarray | None = None  # the stop's centring offset (STOP_CENTRING), hand frame


class VisuomotorController(LeafSystem):
    """inputs depth_image (64x64 ImageDepth32F); outputs X_WE_desired (TCP target for the
    differential IK), gripper_position (1), status (ControllerState)."""

    def __init__(self, policy, start: np.ndarray, iterations: int = 75, motion_noise: MotionNoise | None = None,
                 seed: int = 0, period: float = PERIOD):
        super().__init__()
        unknown = set(SMOOTH_PHASES) - {"descend", "lift"}
        if unknown:
            raise ValueError(f"control.visuomotor.SMOOTH_PHASES: unknown phase(s) {sorted(unknown)}; "
                             "the smooth phases are 'descend' and 'lift'")
        self._policy = policy
        self._iterations = int(iterations)
        self._noise = motion_noise
        self._rng = np.random.default_rng([seed, 7])
        self._period = period
        s0 = ControllerState(believed=np.array(start, float), executed=np.array(start, float))
        self._state = self.DeclareAbstractState(AbstractValue.Make(s0))
        self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(IMAGE_SIZE, IMAGE_SIZE)))
        self.DeclareAbstractOutputPort("X_WE_desired", lambda: AbstractValue.Make(RigidTransform()), self._calc_pose)
        self.DeclareVectorOutputPort("gripper_position", 1, self._calc_gripper)
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(ControllerState()), self._calc_status)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def _update(self, context, state):
        s: ControllerState = replace(context.get_abstract_state(self._state).get_value())
        s.hands = list(s.hands)
        t = context.get_time()
        if s.phase == Phase.APPROACH:
            depth = self.get_input_port(0).Eval(context).data[:, :, 0]
            dist = object_distance(depth)
            s.last_distance = dist
            if s.z_step is None:
                # spread the descent over 80 % of the iterations: the approach ends on distance,
                # with a margin for the arm's lag and the noise
                s.z_step = max(dist - STOP_DISTANCE, 0.0) / max(0.8 * self._iterations, 1) if np.isfinite(dist) else 0.0
            stop = dist <= STOP_DISTANCE or s.iteration >= self._iterations
            if (stop and s.iteration < self._iterations and s.stop_checks < STOP_CHECKS
                    and not clearance_fn(depth, s.believed)(np.zeros((1, 3)))[0]):
                insist = getattr(self._policy, "insist_on_clearance", None)
                if insist is not None and insist():
                    s.stop_checks += 1
                    stop = False  # an approach step at this height (the step down is 0 at the stop)
            if stop:
                s.stop_reason = "distance" if dist <= STOP_DISTANCE else "iterations"
                s.final_executed = s.executed.copy()
                # the grasp height from the surface right under the TCP axis (a neighbour in the
                # wider window may stand taller)
                near = object_distance(depth, GRASP_WINDOW)
                near = near if np.isfinite(near) else dist
                cam_z = s.believed[3] + CAMERA_BEHIND_TCP
                top = cam_z - near if np.isfinite(near) else 0.0
                # the table's height from the same image: with motion noise the believed height
                # drifts (centimetres over an approach), and a clearance counted from where the
                # believed pose puts the table would stop the fingers above a low object
                table = cam_z - table_distance(depth, cam_z)  # the table is at z = 0 in the world
                s.phase, s.phase_start = Phase.DESCEND, t
                s.descend_from = s.believed[3]
                s.descend_to = max(top - GRASP_DEPTH, table + MIN_TCP_Z)
                centring = STOP_CENTRING and getattr(self._policy, "closed_loop", False)
                # the last image's points, placed from the pose where the loop stopped
                pts = (_points_above_table(depth, s.believed, table)
                       if centring or PRESHAPE_HALF_OPEN == "adaptive" or FINGER_CLEARANCE is not None else None)
                stop_pose = s.believed[:3].copy()
                if centring:
                    shift = centring_shift(pts, stop_pose, s.descend_to, STOP_CENTRING)
                    if shift.any():
                        s.centring = shift.copy()
                        s.believed = np.array([*compose(s.believed[:3], shift[None], wrap=False)[0], s.believed[3]])
                        ex = shift if self._noise is None else self._noise.perturb(self._rng, shift, 0.0)[0]
                        s.executed = np.array([*compose(s.executed[:3], ex[None], wrap=False)[0], s.executed[3]])
                        # the grasp height from the surface under the centred TCP axis
                        d = np.hypot(pts[:, 0] - s.believed[0], pts[:, 1] - s.believed[1])
                        if np.any(d < 0.005):
                            s.descend_to = max(float(pts[d < 0.005, 2].max()) - GRASP_DEPTH, table + MIN_TCP_Z)
                if PRESHAPE_HALF_OPEN == "adaptive":
                    # about the axis where the loop stopped: centred, the opening still covers
                    # both of the object's ends as seen from there (wider than about the centred
                    # axis; STOP_CENTRING was measured so)
                    s.gripper = preshape_half_open(pts, stop_pose, s.descend_to)
                elif PRESHAPE_HALF_OPEN is not None:
                    s.gripper = float(PRESHAPE_HALF_OPEN)
                if FINGER_CLEARANCE is not None:
                    s.descend_to = max(s.descend_to, finger_clear_tcp_z(pts, s.believed[:3], s.gripper, FINGER_CLEARANCE))
            else:
                hand = s.believed[:3]
                off = np.asarray(self._policy(depth, s.believed.copy(), s.iteration), dtype=float)
                step = GAIN * off
                n = np.hypot(step[0], step[1])
                if n > MAX_STEP_XY:
                    step[:2] *= MAX_STEP_XY / n
                step[2] = float(np.clip(step[2], -MAX_STEP_THETA, MAX_STEP_THETA))
                dz = -min(s.z_step, max(dist - STOP_DISTANCE, 0.0))
                s.believed = np.array([*compose(hand, step[None], wrap=False)[0], s.believed[3] + dz])
                ex_step, ex_dz = (step, dz) if self._noise is None else self._noise.perturb(self._rng, step, dz)
                s.executed = np.array([*compose(s.executed[:3], ex_step[None], wrap=False)[0], s.executed[3] + ex_dz])
                s.hands.append(s.believed[:3].copy())
                s.iteration += 1
        elif s.phase == Phase.DESCEND:
            a = min((t - s.phase_start) / DESCEND_S, 1.0)
            z_believed = s.descend_from + a * (s.descend_to - s.descend_from)
            s.executed = s.executed.copy()
            s.executed[3] += z_believed - s.believed[3]
            s.believed = s.believed.copy()
            s.believed[3] = z_believed
            if a >= 1.0:
                s.close_from, s.close_start = s.gripper, t
                s.phase, s.phase_start, s.gripper = Phase.CLOSE, t, 0.0
        elif s.phase == Phase.CLOSE:
            if t - s.phase_start >= CLOSE_S:
                s.phase, s.phase_start, s.descend_from = Phase.LIFT, t, s.believed[3]
        elif s.phase == Phase.LIFT:
            a = min((t - s.phase_start) / LIFT_S, 1.0)
            z = s.descend_from + a * LIFT_HEIGHT
            s.executed = s.executed.copy()
            s.executed[3] += z - s.believed[3]
            s.believed = s.believed.copy()
            s.believed[3] = z
            if t - s.phase_start >= LIFT_S + HOLD_S:
                s.phase = Phase.DONE
        state.get_mutable_abstract_state(self._state).set_value(s)

    def _status(self, context) -> ControllerState:
        return context.get_abstract_state(self._state).get_value()

    def _calc_pose(self, context, output):
        s = self._status(context)
        e = s.executed
        smooth = s.phase in (Phase.DESCEND, Phase.LIFT) and s.phase.name.lower() in SMOOTH_PHASES
        if smooth:  # between updates, the target moves on (believed and executed differ by a constant here)
            a = min((context.get_time() - s.phase_start) / (DESCEND_S if s.phase == Phase.DESCEND else LIFT_S), 1.0)
            z = (s.descend_from + a * (s.descend_to - s.descend_from) if s.phase == Phase.DESCEND
                 else s.descend_from + a * a * (3 - 2 * a) * LIFT_HEIGHT)
            e = e.copy()
            e[3] += z - s.believed[3]
        output.set_value(RigidTransform(hand_rotation(e[2]), [e[0], e[1], e[3]]))

    def _calc_gripper(self, context, output: BasicVector):
        s = self._status(context)
        q = s.gripper
        if CLOSE_SPEED and s.phase >= Phase.CLOSE:  # the command ramps shut (evaluated at every plant step)
            q = max(s.gripper, s.close_from - CLOSE_SPEED * (context.get_time() - s.close_start))
        output.SetFromVector([q])

    def _calc_status(self, context, output):
        output.set_value(self._status(context))
