"""Where a visuomotor trial's (and a dataset sample's) wall time goes, as shares of that wall time.

    python benchmarks/profile_visuomotor.py [--scenario clutter] [--trials 3] [--method ctr]
    python benchmarks/profile_visuomotor.py --dataset [--chunks 2]
    python benchmarks/profile_visuomotor.py ... --json FILE   (the table as JSON too)

It times the code on PYTHONPATH (the baseline tree as well: benchmarks/visuomotor_bench.py runs it
in both) by wrapping, in this process only, the Python functions a trial runs: every wrapper
records its own time less that of the wrapped calls made inside it (exclusive time), so the rows
add up to the wall time. "physics stepping" is what is left of Simulator.AdvanceTo when every
Python callback is taken out: the plant's discrete step (contact, solver), SceneGraph, the
differential IK and the other C++ systems, and pybind's cost of calling into Python.

Shares, not seconds, are the figures to compare: the machine is shared, and its load moves the
seconds (a ratio within one run does not move with it).
"""

from __future__ import annotations

import argparse
import functools
import json
import tempfile
import time
from collections import defaultdict

import numpy as np


class Clock:
    """Exclusive time per category of the wrapped functions (a stack of open calls)."""

    def __init__(self):
        self.exclusive = defaultdict(float)
        self.calls = defaultdict(int)
        self._stack = []  # [category, start, time of the wrapped calls inside]

    def wrap(self, owner, name: str, category: str) -> bool:
        """Wraps owner.name (a class's method or a module's function) under `category`; False where
        the code on the path has no such attribute."""
        fn = owner.__dict__.get(name) if isinstance(owner, type) else getattr(owner, name, None)
        if fn is None:
            return False
        clock = self

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            frame = [category, time.perf_counter(), 0.0]
            clock._stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                clock._stack.pop()
                inclusive = time.perf_counter() - frame[1]
                clock.exclusive[category] += inclusive - frame[2]
                clock.calls[category] += 1
                if clock._stack:
                    clock._stack[-1][2] += inclusive

        setattr(owner, name, timed)
        return True

    def reset(self):
        self.exclusive.clear()
        self.calls.clear()


def instrument_trial(clock: Clock):
    """Wraps the trial's Python: before any diagram is built (the systems bind their methods then)."""
    from drake_grasp.core import camera, cell, outcome
    from drake_grasp.visuomotor import controller, costtogo, policies, trial

    W = clock.wrap
    W(trial, "settle_objects", "settling (physics before the trial)")
    W(trial, "build_visuomotor_diagram", "diagram build (station, IK, systems, contexts)")
    W(trial, "simulate_trial", "physics stepping + C++ systems (AdvanceTo less Python)")
    W(trial, "true_grasps", "true grasps (scene truth: build and approach's end)")
    W(trial, "_move_target", "the push (clutter-moving)")
    W(trial._TrialWatch, "__call__", "trial watch (Simulator monitor, every step)")
    W(outcome.OutcomeMonitor, "_step", "outcome monitor (per-step callback)")
    W(outcome.OutcomeMonitor, "_update", "outcome monitor (per-step callback)")
    for name in ("_update", "_approach", "_stop", "_descend", "_close", "_lift", "_calc_pose", "_calc_gripper",
                 "_calc_phase", "_calc_status"):
        W(controller.VisuomotorController, name, "controller (phases, outputs)")
    W(controller.VisuomotorController, "_choose", "policy Python (sampling, refine, commitment)")
    W(camera.DepthNoise, "_calc", "rendering (RgbdSensor depth, 64x64)")
    W(camera.DepthNoiseModel, "apply", "depth noise")
    for name in ("predictor", "image_features", "head"):
        W(costtogo.CostToGoNet, name, "network (torch)")
    W(policies, "detect_top_grasps", "detector (gpd)")
    W(cell.GripperDesiredState, "_calc", "station Python systems (gripper command, tcp pose)")
    W(cell.FramePose, "_calc", "station Python systems (gripper command, tcp pose)")
    W(trial.SceneTruth, "get", "station Python systems (gripper command, tcp pose)")


def instrument_dataset(clock: Clock):
    from drake_grasp.core import camera, scene
    from drake_grasp.visuomotor import dataset

    W = clock.wrap
    W(dataset, "_chunk", "rest (draws, arrays, bookkeeping)")
    W(dataset, "place_scene", "scene placement")
    W(dataset, "true_grasps", "true grasps (labels' truth)")
    W(dataset, "cost_to_go", "labels (cost-to-go of the offsets)")
    W(dataset, "offsets_near_grasps", "labels (cost-to-go of the offsets)")
    W(dataset, "sample_offsets", "labels (cost-to-go of the offsets)")
    for name in ("render", "render_depth", "show", "_park"):
        W(scene.SceneRenderer, name, "rendering (poses + VTK)")
    W(camera.DepthNoiseModel, "apply", "depth noise")
    W(np, "savez_compressed", "writing the chunk (npz)")


def table(clock: Clock, wall: float, n: int, unit: str) -> list[dict]:
    rows = [{"part": k, "seconds_per_" + unit: v / n, "share": v / wall, "calls_per_" + unit: clock.calls[k] / n}
            for k, v in sorted(clock.exclusive.items(), key=lambda kv: -kv[1])]
    rest = wall - sum(clock.exclusive.values())
    rows.append({"part": "unaccounted (harness)", "seconds_per_" + unit: rest / n, "share": rest / wall,
                 "calls_per_" + unit: 0})
    return rows


def print_table(title: str, rows: list[dict], wall_per: float, unit: str):
    print(f"\n### {title}: {wall_per:.2f} s wall per {unit}\n")
    print(f"| part | s per {unit} | share of wall | calls per {unit} |")
    print("|---|---:|---:|---:|")
    for r in rows:
        print(f"| {r['part']} | {r['seconds_per_' + unit]:.3f} | {100 * r['share']:.1f} % | {r['calls_per_' + unit]:.0f} |")


def profile_trials(scenario: str, method: str, trials: int, seed: int = 0) -> dict:
    import torch

    torch.set_num_threads(1)  # as a campaign worker
    from drake_grasp.visuomotor import trial as E

    clock = Clock()
    instrument_trial(clock)
    if method in E.NETWORK_METHODS:
        E.default_model()  # loaded once per process, as in a worker
    E.run_visuomotor_trial(E.visuomotor_specs(scenario, method, 1, seed=seed + 1)[0])  # warm: VTK, torch, caches
    clock.reset()
    t0 = time.perf_counter()
    specs = E.visuomotor_specs(scenario, method, trials, seed=seed)
    for spec in specs:
        E.run_visuomotor_trial(spec)
    wall = time.perf_counter() - t0
    return {"scenario": scenario, "method": method, "trials": trials, "wall_s_per_trial": wall / trials,
            "rows": table(clock, wall, trials, "trial")}


def warm_grasp_cache(D) -> None:
    """The antipodal grasps of every pool model sampled once (cost.object_grasps caches them per
    process): a long generation's steady state, where each model's first use is long past."""
    from drake_grasp.visuomotor.cost import object_grasps

    for model in D._W["renderer"].pool.values():
        object_grasps(model)


def profile_dataset(chunks: int, seed: int = 0) -> dict:
    from drake_grasp.visuomotor import dataset as D

    clock = Clock()
    instrument_dataset(clock)
    D._init()
    warm_grasp_cache(D)
    out = tempfile.mkdtemp(prefix="vm_profile_")
    D._chunk((out, chunks, seed))  # warm: VTK, the object grasp cache of its models
    clock.reset()
    t0 = time.perf_counter()
    images = 0
    for c in range(chunks):
        images += D._chunk((out, c, seed))[1]
    wall = time.perf_counter() - t0
    return {"chunks": chunks, "images": images, "images_per_s": images / wall, "wall_s_per_image": wall / images,
            "rows": table(clock, wall, images, "image")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="clutter")
    ap.add_argument("--method", default="ctr")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dataset", action="store_true", help="profile dataset chunks instead of trials")
    ap.add_argument("--chunks", type=int, default=2, help="dataset chunks (8 scenes, 128 images each)")
    ap.add_argument("--json", help="also write the result here")
    args = ap.parse_args(argv)
    if args.dataset:
        res = profile_dataset(args.chunks, args.seed)
        print_table(f"dataset sample ({res['images']} images, {res['images_per_s']:.0f} images/s on 1 core)",
                    res["rows"], res["wall_s_per_image"], "image")
    else:
        res = profile_trials(args.scenario, args.method, args.trials, args.seed)
        print_table(f"{args.scenario} / {args.method} trial ({args.trials} trials)", res["rows"],
                    res["wall_s_per_trial"], "trial")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    return res


if __name__ == "__main__":
    main()
