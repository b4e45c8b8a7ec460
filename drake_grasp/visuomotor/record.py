"""A visuomotor trial's record, and what is read from records: failure kinds, campaign summaries.

The record is stored as a dict with the key names of every earlier version whose meaning is the
same (`VisuomotorRecord.to_dict`), so the report and the analysis tools read old and new records
alike; records of variants since deleted may carry more keys (stop_checks, centring_m,
close_distance_m), which nothing reads.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass

import numpy as np

from drake_grasp.core.outcome import LIFT_SUCCESS_HEIGHT
from drake_grasp.core.stats import wilson

CLOSED_Q = 0.002  # m: a finger this near the centre line has closed on nothing


@dataclass
class VisuomotorRecord:
    """One trial. success: after the lift an object is >= 5 cm above where it was when the approach
    ended and touches both fingers (None: the approach only was run); distances: of the hand to the
    closest true grasp, at the start and when the approach ended (against the scene then)."""

    key: str
    # the spec (VisuomotorSpec.as_dict)
    scenario: str
    method: str
    trial: int
    seed: int
    iterations: int
    motion_noise: bool
    weights: list | None
    objects: list
    success: bool | None
    held: str | None  # the key of the object held
    lifts: dict  # object key -> {"rise_m", "fingers_touching"} at the judgement
    gripper_q: float  # a finger's opening at the end
    gripper_q_closed: float | None  # and when the lift began
    # None (held), "not_lifted", "not_finished" (the grasp motion did not end in time), "approach_only"
    failure: str | None
    init_distance_m: float
    final_distance_m: float | None
    iterations_run: int
    stop: str  # why the approach ended: "distance", "iterations"; "timeout"
    stop_distance_m: float | None  # the object distance in the last image
    believed_error_m: float | None  # the hand's actual xy against the controller's belief, at the stop
    true_grasps: int
    scene_attempt: int
    settle_s: float
    moved: dict | None  # clutter-moving: the push
    sim_s: float
    sim_wall_s: float
    wall_s: float
    physics_retry: dict | None = None  # set by run_trial_record when a diverged solve was run again

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["physics_retry"] is None:
            del d["physics_retry"]
        return d


def error_record(spec: dict, key: str, error: BaseException, traceback_text: str) -> dict:
    """The stored record of a trial that raised (a bug, not an outcome: kept visible in the results)."""
    return {"key": key, **spec, "success": False, "failure": f"error: {type(error).__name__}: {error}",
            "traceback": traceback_text}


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
