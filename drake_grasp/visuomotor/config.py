"""The visuomotor system's typed configuration: what the controller, its policies and a campaign do,
as frozen dataclasses, loaded from and saved to YAML with pydrake's yaml_load_typed /
yaml_dump_typed. Nothing in the system reads a module global to decide how it behaves: the trial
builder hands these to the controller and the policies, and a study is a config file
(`--config study.yaml`), not an edit of the source.

A campaign's identity (what the results store compares on resume) is its serialised config with the
weights replaced by their SHA-256s, and the version numbers of the code that the config does not
describe (`campaign_identity`).

    scenario: clutter
    method: ctr
    iterations: 75
    motion_noise: true
    weights: []               # network methods; empty: the default pair
    seed: 0
    trials: 400
    controller: {stop_distance_m: 0.12, close_speed_m_s: 0.075, preshape: adaptive, ...}
    policy: {samples: 256, switch_margin_m: 0.01, turn_cost_m_per_rad: 0.01, ensemble: max, ...}
    noise_model: {scale: 0.25, xy_m: 0.002, z_m: 0.001, theta_rad: 0.0349...}

Every field may be left out (its default is kept).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from drake_grasp.visuomotor.cost import METRIC_VERSION

SCENARIOS = ("single", "clutter", "clutter-moving")
METHODS = ("ctr", "reg", "reg+ctr", "gpd", "oracle")
NETWORK_METHODS = ("ctr", "reg", "reg+ctr")
PRESHAPES = ("adaptive", "open", "fixed")
ENSEMBLE_RULES = ("max", "mean")

# The versions of what the config does not describe, recorded in every campaign's identity.
# controller 2: the fingers' clearance above the table measured in the last image (1: from the
#    believed pose, which drifts under motion noise); 3: the adaptive pre-shape and the close's speed
#    exist (ControllerConfig.preshape, close_speed_m_s)
CONTROLLER_VERSION = 3
# policy 2: ctr and the oracle commit to a goal and the network methods average the prediction over
#    the image's symmetric views; 3: and they pay a cost for turning
POLICY_VERSION = 3
# scene 2: scenes settle under physics before the trial
SCENE_VERSION = 2
IDENTITY_FORMAT = 2  # 1: the hand-kept keys of campaigns before the typed config (see migrate.py)


@dataclass(frozen=True)
class ControllerConfig:
    """The closed loop's stop and the fixed grasp motion after it."""

    stop_distance_m: float = 0.12  # the approach ends this close to the object seen in the image centre
    max_step_xy_m: float = 0.01  # per iteration
    max_step_theta_rad: float = math.radians(10)
    gain: float = 0.2  # the step is this fraction of the chosen offset
    descent_fraction: float = 0.8  # the start distance is spread over this fraction of the iterations
    grasp_depth_m: float = 0.02  # the pads' centre below the top of the object seen last
    min_tcp_z_m: float = 0.017  # the TCP this high above the table seen last (fingertips 15 mm beyond it)
    # the table seen in the last image: the far end (table_percentile) of the depths within
    # table_band_m of where the believed pose puts it, if at least table_min_fraction of the image is there
    table_band_m: float = 0.03
    table_percentile: float = 90.0
    table_min_fraction: float = 0.05
    lift_height_m: float = 0.10
    period_s: float = 0.1  # one control iteration per period
    descend_s: float = 1.0
    close_s: float = 0.8
    lift_s: float = 1.0
    hold_s: float = 0.5
    central_window_px: int = 12  # half-size of the window whose near surface is "the object distance"
    grasp_window_px: int = 4  # half-size of the window under the TCP axis that sets the grasp height
    # the gripper's half-opening during the descent: "adaptive" (what the last image shows under the
    # TCP, `preshape_half_open`), "open" (fully), "fixed" (preshape_fixed_m)
    preshape: str = "adaptive"
    preshape_fixed_m: float = 0.035
    close_speed_m_s: float = 0.075  # each finger closes at this speed; 0: a step

    def validate(self) -> None:
        if self.preshape not in PRESHAPES:
            raise ValueError(f"controller.preshape {self.preshape!r}: choose one of {', '.join(PRESHAPES)}")
        if self.period_s <= 0:
            raise ValueError(f"controller.period_s must be > 0, not {self.period_s}")
        if self.close_speed_m_s < 0:
            raise ValueError(f"controller.close_speed_m_s must be >= 0 (0: a step), not {self.close_speed_m_s}")


@dataclass(frozen=True)
class PolicyConfig:
    """How the policies choose the offset to go toward."""

    samples: int = 256  # offsets sampled per iteration (ctr)
    one_shot_samples: int = 4096  # offsets sampled once (reg)
    goal_samples: int = 32  # offsets sampled about the committed goal (ctr)
    late_switch_m: float = 0.06  # closer than the stop distance + this, the committed goal is only refined
    switch_margin_m: float = 0.01  # predicted cost a new goal must save to replace the committed one
    turn_cost_m_per_rad: float = 0.01  # added to an offset's cost for its yaw
    # several networks: an offset costs the largest ("max") or the mean ("mean") of their predictions
    ensemble: str = "max"

    def validate(self) -> None:
        if self.ensemble not in ENSEMBLE_RULES:
            raise ValueError(f"policy.ensemble {self.ensemble!r}: choose one of {', '.join(ENSEMBLE_RULES)}")
        if min(self.samples, self.one_shot_samples, self.goal_samples) < 1:
            raise ValueError("policy: samples, one_shot_samples and goal_samples must be >= 1")


@dataclass(frozen=True)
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


@dataclass(frozen=True)
class VisuomotorConfig:
    """A campaign: which trials, run how."""

    scenario: str = "single"
    method: str = "ctr"
    iterations: int = 75
    motion_noise: bool = False  # every commanded step executed with an error (noise_model)
    weights: tuple[str, ...] = ()  # the network methods' state_dict files; empty: the default pair
    seed: int = 0  # trial seeds derive from (seed, scenario, trial)
    trials: int = 400
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    noise_model: MotionNoise = field(default_factory=MotionNoise)
    # the objects scenes are drawn from: catalogue names or object library entries (core.library),
    # placed in their rest poses; empty: the default pool (the catalogue and the held-out shapes)
    objects: tuple[str, ...] = ()

    def validate(self) -> None:
        if self.objects:  # hook for imported objects: names must resolve, clutter needs five
            from drake_grasp.core.objects import get_object

            for name in self.objects:
                get_object(name)
            if self.scenario == "clutter" and len(set(self.objects)) < 5:
                raise ValueError(f"objects: clutter scenes place 5 distinct objects; {len(set(self.objects))} given")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario {self.scenario!r}: choose one of {', '.join(SCENARIOS)}")
        if self.method not in METHODS:
            raise ValueError(f"method {self.method!r}: choose one of {', '.join(METHODS)}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, not {self.iterations}")
        if self.weights:
            if self.method not in NETWORK_METHODS:
                raise ValueError(f"weights are for the network methods ({', '.join(NETWORK_METHODS)}), "
                                 f"not {self.method!r}")
            for w in self.weights:
                if not Path(w).is_file():
                    raise ValueError(f"weights file not found: {w}")
        self.controller.validate()
        self.policy.validate()


# ---- YAML ----------------------------------------------------------------------------------------
# yaml_load_typed fills a default instance field by field (setattr), which a frozen dataclass
# refuses: it loads into a mutable twin of the same fields (tuples as lists), converted back after.
@functools.cache
def _twin(cls):
    hints = typing.get_type_hints(cls)
    return dataclasses.make_dataclass(f"{cls.__name__}Yaml", [(f.name, _twin_type(hints[f.name]))
                                                               for f in dataclasses.fields(cls)])


def _twin_type(t):
    if dataclasses.is_dataclass(t):
        return _twin(t)
    if typing.get_origin(t) is tuple:
        return list[typing.get_args(t)[0]]
    return t


def _to_twin(obj):
    if dataclasses.is_dataclass(obj):
        return _twin(type(obj))(**{f.name: _to_twin(getattr(obj, f.name)) for f in dataclasses.fields(obj)})
    return list(obj) if isinstance(obj, tuple) else obj


def _from_twin(cls, obj):
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        t, v = hints[f.name], getattr(obj, f.name)
        out[f.name] = _from_twin(t, v) if dataclasses.is_dataclass(t) else tuple(v) if isinstance(v, list) else v
    return cls(**out)


def load_config(path=None, data: str | None = None, base: VisuomotorConfig | None = None,
                **overrides) -> VisuomotorConfig:
    """The config of a YAML file `path` (or YAML text `data`; neither: the defaults) laid over `base`
    (default: the defaults), then the top-level `overrides` (e.g. scenario="clutter", from command
    line flags; None values are ignored). Unknown fields are an error naming them."""
    config = base or VisuomotorConfig()
    if path is not None or data is not None:
        try:
            loaded = yaml_load_typed(schema=_twin(VisuomotorConfig), filename=None if path is None else str(path),
                                     data=data, defaults=_to_twin(config))
        except RuntimeError as e:
            raise ValueError(f"{path or 'config'}: {e}") from None
        config = _from_twin(VisuomotorConfig, loaded)
    return with_overrides(config, {k: v for k, v in overrides.items() if v is not None})


def with_overrides(config, overrides: dict):
    """`config` with fields replaced; keys may be dotted ("controller.close_speed_m_s")."""
    top, nested = {}, {}
    for k, v in overrides.items():
        head, _, rest = k.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = v
        else:
            top[head] = tuple(v) if isinstance(v, list) else v
    names = {f.name for f in dataclasses.fields(config)}
    unknown = sorted((set(top) | set(nested)) - names)
    if unknown:
        raise ValueError(f"{type(config).__name__}: no field(s) {', '.join(unknown)}")
    for head, sub in nested.items():
        top[head] = with_overrides(getattr(config, head), sub)
    return dataclasses.replace(config, **top)


def dump_config(config: VisuomotorConfig, path=None) -> str:
    """The YAML text of `config` (written to `path` if given)."""
    text = yaml_dump_typed(_to_twin(config))
    if path is not None:
        Path(path).write_text(text)
    return text


def as_plain(obj) -> dict:
    """A config dataclass as plain data (tuples as lists): what JSON and the store hold."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(obj).items()}


# ---- a campaign's identity -----------------------------------------------------------------------
def code_versions() -> dict:
    """The versions of the code that decide outcomes beyond the config."""
    return {"controller": CONTROLLER_VERSION, "policy": POLICY_VERSION, "scene": SCENE_VERSION,
            "metric": METRIC_VERSION}


def campaign_identity(config: VisuomotorConfig, trial0_seed: int | None, weights_sha256: list[str] | None,
                      versions: dict | None = None) -> dict:
    """What a campaign's trials depend on: its serialised config, with the seed as trial 0's seed (a
    campaign may grow on resume: trial seeds derive from (seed, scenario, trial)), the weights as
    their SHA-256s (network methods only) and the code versions. Resuming with another is refused."""
    identity = {"format": IDENTITY_FORMAT, "scenario": config.scenario, "method": config.method,
                "iterations": config.iterations, "motion_noise": config.motion_noise, "trial0_seed": trial0_seed,
                "controller": as_plain(config.controller), "policy": as_plain(config.policy),
                "noise_model": as_plain(config.noise_model), "versions": dict(versions or code_versions())}
    if config.method in NETWORK_METHODS:
        identity["weights_sha256"] = list(weights_sha256 or [])
    if config.objects:  # only when set: the default pool's identities are unchanged
        from drake_grasp.core.library import object_hashes

        identity["objects"] = list(config.objects)
        identity["object_sha256"] = object_hashes(config.objects)
    return identity


def config_of_identity(identity: dict, weights=()) -> VisuomotorConfig:
    """The config a stored campaign identity describes (its seed as 0 and its trials as 400: the
    identity records trial 0's seed, not the base seed; `weights`: the files to run it with)."""
    return VisuomotorConfig(scenario=identity["scenario"], method=identity["method"],
                            iterations=identity["iterations"], motion_noise=identity["motion_noise"],
                            weights=tuple(str(w) for w in weights),
                            controller=ControllerConfig(**identity["controller"]),
                            policy=PolicyConfig(**identity["policy"]),
                            noise_model=MotionNoise(**identity["noise_model"]))
