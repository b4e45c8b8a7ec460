"""The Niryo protocol's metrics (definitions 2.4-2.7) with Wilson 95 % intervals.

Grasp Success Rate (GSR) = successful grasps / trials; Completion Rate (CR) = completed
trajectories / successful grasps. Mean GSR and Mean CR average the per-(object, pose) rates
(in percent). A group with no successful grasp has no CR: it is left out of the Mean CR and
counted in `cr_undefined_groups` (an empty ratio is not a zero).

Per-scene agreement: a scene-GDP cell (object, pose, GDP) agrees when all its trials end the same
way (the same outcome: completed, or the same failure reason). The fraction of agreeing cells says
how much the trials of a scene vary: 1.0 means each cell is one outcome counted as many times as it
has trials, and the intervals then overstate how much was measured.

Intervals: Wilson 95 % intervals of the pooled counts. For GSR the pooled rate equals the mean
(every group has as many trials). For CR the groups have different numbers of successful grasps,
so the pooled CR (all completed / all successful) can differ from the Mean CR: both are reported,
and `pooled_cr_ci95` is the interval of the pooled CR, not of the mean.
"""

from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np

from drake_grasp.core.stats import Z95, wilson  # noqa: F401  (re-exported: the protocol's intervals)

def rate(k: int, n: int) -> dict:
    lo, hi = wilson(k, n)
    return {"k": k, "n": n, "rate": (k / n) if n else None, "ci95": [lo, hi]}


def group_rates(records: list[dict]) -> dict:
    """Per (object, pose): GSR and CR with intervals."""
    groups = defaultdict(list)
    for r in records:
        groups[(r["object"], r["pose"])].append(r)
    out = {}
    for (obj, pose), rs in sorted(groups.items()):
        s = sum(bool(r["success"]) for r in rs)
        c = sum(bool(r["completed"]) for r in rs)
        out[f"{obj}/{pose}"] = {"object": obj, "pose": pose, "trials": len(rs), "gsr": rate(s, len(rs)), "cr": rate(c, s)}
    return out


def outcome(r: dict) -> str:
    """One trial's outcome class: "completed", "grasped" (held, not completed, no reason) or its failure."""
    if r.get("failure"):
        return str(r["failure"])
    return "completed" if r.get("completed") else ("grasped" if r.get("success") else "failed")


def agreement(records: list[dict]) -> dict:
    """Per-scene agreement: cells (object, pose, GDP) whose trials all share one outcome."""
    cells = defaultdict(list)
    for r in records:
        cells[(r["object"], r["pose"], r.get("gdp", ""))].append(outcome(r))
    mixed = {f"{o}/{p}/{g}": dict(sorted(Counter(v).items())) for (o, p, g), v in sorted(cells.items())
             if len(set(v)) > 1}
    n = len(cells)
    return {"cells": n, "agreeing": n - len(mixed), "fraction": (n - len(mixed)) / n if n else None, "mixed": mixed}


def summarise(records: list[dict]) -> dict:
    """Mean GSR / CR (percent, definitions 2.5 and 2.7), pooled intervals, failures, timings."""
    groups = group_rates(records)
    gsrs = [g["gsr"]["rate"] for g in groups.values()]
    crs = [g["cr"]["rate"] for g in groups.values() if g["cr"]["rate"] is not None]
    n = len(records)
    s = sum(bool(r["success"]) for r in records)
    c = sum(bool(r["completed"]) for r in records)
    lo, hi = wilson(s, n)
    clo, chi = wilson(c, s)
    failures = Counter(r["failure"] for r in records if r["failure"])
    return {
        "trials": n,
        "mean_gsr": 100 * float(np.mean(gsrs)) if gsrs else None,
        "mean_gsr_ci95": [None if lo is None else 100 * lo, None if hi is None else 100 * hi],
        "mean_cr": 100 * float(np.mean(crs)) if crs else None,
        "pooled_cr": 100 * c / s if s else None,
        "pooled_cr_ci95": [None if clo is None else 100 * clo, None if chi is None else 100 * chi],
        "cr_undefined_groups": sum(1 for g in groups.values() if g["cr"]["rate"] is None),
        "successes": s,
        "completed": c,
        "failures": dict(sorted(failures.items())),
        "inference_ms": timing([r.get("inference_ms") for r in records]),
        "pose_generation_ms": timing([r.get("pose_generation_ms") for r in records]),
        "agreement": agreement(records),
        "groups": groups,
    }


def timing(values) -> dict:
    v = np.array([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return {"mean": None, "p95": None, "n": 0}
    return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95)), "n": int(v.size)}


def by_gdp(records: list[dict]) -> dict:
    out = {}
    for gdp in sorted({r["gdp"] for r in records}):
        out[gdp] = summarise([r for r in records if r["gdp"] == gdp])
    return out
