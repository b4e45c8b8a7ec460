"""The visuomotor policies: an Observation (depth image, believed hand, iteration) -> the hand-frame
offset (x, y, θ) to go toward. Stateless objects behind one interface (`Policy`): what a policy
remembers between images (its committed goal) is handed in and returned, and the controller keeps
it in the Context, with the random stream the policy draws from.

    ctr       the cost network over sampled offsets, every iteration (committed goal)
    reg       the cost network once, on the first image, over a dense sample; then open loop
    reg+ctr   reg for the first half of the iterations, then ctr
    gpd       a one-shot point-cloud antipodal detector on the first image; then open loop
    oracle    the true cost-to-go (tests: the loop itself reaches a true grasp)

The network methods average each prediction over the image's four symmetric views
(`CostToGoNet.predictor(symmetric=True)`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from drake_grasp.core.pointcloud import depth_to_world, detect_top_grasps
from drake_grasp.visuomotor.config import PolicyConfig
from drake_grasp.visuomotor.cost import compose, cost_to_go, relative
from drake_grasp.visuomotor.dataset import hand_camera_pose, offset_box


@dataclass(frozen=True, eq=False)
class Observation:
    """What a policy is given for one image: the depth (metres), the believed hand (x, y, θ, tcp z),
    the iteration, the controller's object distance in this image and its stop distance; where the
    policy asks for the truth (`needs_truth`), the plant's hand (x, y, θ, tcp z) and the scene's true
    grasp poses (N, 3)."""

    depth: np.ndarray
    hand: np.ndarray
    iteration: int
    distance: float
    stop_distance: float
    actual_hand: np.ndarray | None = None
    true_poses: np.ndarray | None = None


class Policy(Protocol):
    """needs_truth: the controller hands it the plant's hand and the true grasps (the oracle).
    initial_state(): its memory before the first image. choose(obs, memory, rng) -> (offset (3,),
    new memory); it draws only from `rng`."""

    needs_truth: bool

    def initial_state(self): ...

    def choose(self, obs: Observation, memory, rng: np.random.Generator) -> tuple[np.ndarray, object]: ...


@dataclass(frozen=True, eq=False)
class Goal:
    """A policy's memory: the world hand pose (x, y, θ) it goes toward; None before the first image."""

    pose: np.ndarray | None = None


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


def network_cost(model, depth) -> Callable[[np.ndarray], np.ndarray]:
    """The network methods' cost of offsets in this image: the prediction over the symmetric views
    (convolutions once per image)."""
    return model.predictor(depth, symmetric=True)


class CommittedPolicy:
    """The closed loop's choice: the minimum cost over offsets sampled in the action box, committed
    to. The chosen pose (the goal, kept in the believed world frame) is re-found in every new image
    among offsets near it; the loop switches to the best pose of the whole box only when that costs
    less by more than the switch margin, and not at all near the stop. Without the commitment, two
    grasps of near-equal cost on two neighbouring objects win in turn and the proportional steps
    toward them average out between the objects (clutter); a goal whose object has moved away costs
    more in the new image and is given up. `cost_fn(obs)` returns the cost of offsets."""

    needs_truth = False

    def __init__(self, config: PolicyConfig = PolicyConfig()):
        self.config = config

    def cost_fn(self, obs: Observation) -> Callable[[np.ndarray], np.ndarray]:
        raise NotImplementedError

    def initial_state(self) -> Goal:
        return Goal()

    def choose(self, obs: Observation, memory: Goal, rng) -> tuple[np.ndarray, Goal]:
        c = self.config
        lo, hi = offset_box()
        hand = obs.hand
        o = rng.uniform(lo, hi, (c.samples, 3))
        o[0] = 0.0  # staying put is always a candidate
        raw = self.cost_fn(obs)
        # turning costs a little: where the cost hardly depends on the yaw (a standing cylinder,
        # a sphere) the least turn wins, instead of a yaw the network happens to prefer relative
        # to the view, which moves with the hand and would be chased round and round
        cost = lambda x: raw(x) + c.turn_cost_m_per_rad * np.abs(x[:, 2])  # noqa: E731
        best = refine(cost, o, rng)
        if memory.pose is not None:
            g = relative(hand[:3], memory.pose[None])[0]
            near = g + rng.normal(0, 1, (c.goal_samples, 3)) * [0.005, 0.005, math.radians(5)]
            near = np.clip(np.vstack([g[None], near]), lo, hi)
            costs = cost(np.vstack([best[None], near]))
            # near the stop a switch could not be followed through: the goal is only refined then
            late = obs.distance < obs.stop_distance + c.late_switch_m
            if late or costs[0] >= np.min(costs[1:]) - c.switch_margin_m:
                best = near[int(np.argmin(costs[1:]))]
        return best, Goal(compose(hand[:3], best[None])[0])


class NetworkPolicy(CommittedPolicy):
    """ctr: the cost network's prediction (averaged over the image's symmetric views)."""

    def __init__(self, model, config: PolicyConfig = PolicyConfig()):
        super().__init__(config)
        self.model = model

    def cost_fn(self, obs: Observation):
        return network_cost(self.model, obs.depth)


class OraclePolicy(CommittedPolicy):
    """The true cost-to-go in place of the network, with the same commitment: the offsets' costs are
    those of the poses they lead to from the *actual* hand pose against the scene's true grasps (a
    perfect cost oracle: a test of the loop itself)."""

    needs_truth = True

    def cost_fn(self, obs: Observation):
        actual, truth = obs.actual_hand[:3], obs.true_poses
        return lambda x: cost_to_go(compose(actual, x), truth)


class OneShotPolicy:
    """Chooses a world hand pose once, from the first image (`choose_pose(obs, rng)`), then goes
    there with no more vision."""

    needs_truth = False

    def __init__(self, choose_pose):
        self.choose_pose = choose_pose

    def initial_state(self) -> Goal:
        return Goal()

    def choose(self, obs: Observation, memory: Goal, rng) -> tuple[np.ndarray, Goal]:
        if memory.pose is None:
            memory = Goal(np.asarray(self.choose_pose(obs, rng), dtype=float))
        return relative(obs.hand[:3], memory.pose[None])[0], memory


def network_one_shot(model, config: PolicyConfig = PolicyConfig()):
    """reg's one choice: the refined minimum of the network's cost over a dense uniform sample."""

    def choose(obs: Observation, rng):
        lo, hi = offset_box()
        o = rng.uniform(lo, hi, (config.one_shot_samples, 3))
        return compose(obs.hand[:3], refine(network_cost(model, obs.depth), o, rng)[None])[0]

    return choose


def gpd_one_shot(camera):
    """gpd's one choice: the best top grasp of the point-cloud antipodal detector on the image
    (`camera`: the CameraModel the depth was taken with); the hand's own pose if it finds none."""

    def choose(obs: Observation, rng):
        pts = depth_to_world(obs.depth, camera, hand_camera_pose(obs.hand[:3], obs.hand[3]))
        found = detect_top_grasps(pts, rng)
        return found[0][0] if found else np.array(obs.hand[:3])

    return choose


@dataclass(frozen=True, eq=False)
class SwitchMemory:
    first: object
    then: object


class SwitchPolicy:
    """`first` for the first `n` iterations, then `then` (each with its own memory)."""

    def __init__(self, first: Policy, then: Policy, n: int):
        self.first, self.then, self.n = first, then, int(n)
        self.needs_truth = bool(first.needs_truth or then.needs_truth)

    def initial_state(self) -> SwitchMemory:
        return SwitchMemory(self.first.initial_state(), self.then.initial_state())

    def choose(self, obs: Observation, memory: SwitchMemory, rng) -> tuple[np.ndarray, SwitchMemory]:
        if obs.iteration < self.n:
            off, m = self.first.choose(obs, memory.first, rng)
            return off, SwitchMemory(m, memory.then)
        off, m = self.then.choose(obs, memory.then, rng)
        return off, SwitchMemory(memory.first, m)


def build_policy(method: str, config: PolicyConfig, iterations: int, model=None, camera=None) -> Policy:
    """The policy of `method` (config.METHODS); `model`: the cost network (network methods),
    `camera`: the wrist camera's CameraModel (gpd)."""
    if method == "ctr":
        return NetworkPolicy(model, config)
    if method == "reg":
        return OneShotPolicy(network_one_shot(model, config))
    if method == "reg+ctr":
        return SwitchPolicy(OneShotPolicy(network_one_shot(model, config)), NetworkPolicy(model, config),
                            iterations // 2)
    if method == "gpd":
        return OneShotPolicy(gpd_one_shot(camera))
    if method == "oracle":
        return OraclePolicy(config)
    raise ValueError(f"method {method!r}: no such policy")
