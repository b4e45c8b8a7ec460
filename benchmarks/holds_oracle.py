"""Does ground truth that holds pick better grasps, judged by the trial's own physics? (issue 33, point 4)

The visuomotor oracle drives the hand to the closest true grasp of the scene and grasps there: its
success rate is the success of the ground truth itself. This runs the oracle on the same scenes
twice, with the true grasps as the labels define them today (antipodal, fingers clear of table and
objects: `cost.true_grasps`) and with only those that held in the gripper-only physics test
(`holdtruth.HoldChecked`, the tables of `drake-grasp holds build visuomotor`), and compares the
outcomes, which the full trial physics judges (a lift and the monitor, as every trial).

The scenes: the `single` scenario's 400 (seed 0), or drawn from --scene-objects only; of them
those whose object has hold tables of --height in --holds and settles within 5 degrees of a
tabled orientation (results/holds covers every object of the trials at centre height, the
catalogue at executed height).

    python benchmarks/holds_oracle.py --holds results/holds [--height centre|executed] [--motion-noise] [--trials 400]

Writes benchmarks/holds_oracle[_noise].json: per truth, successes per object, and the trials that
differ.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path

from drake_grasp.core.stats import sign_test

_H = {}


def _init(holds_dir, height="centre"):
    from drake_grasp.visuomotor.holdtruth import HoldChecked

    _H["holds"] = HoldChecked(holds_dir, height=height)


def _run(job):
    """(truth, trial, record); record None where the object settled more than HoldChecked.SNAP_DEG
    away from every orientation that has a table (a shape placed on an unstable face tips or rolls):
    that scene is left out of both arms."""
    spec, truth = job
    from drake_grasp.core.holds import MissingHoldTable
    from drake_grasp.visuomotor.trial import build_visuomotor_diagram, run_trial_record, simulate_trial

    holds = _H["holds"]

    def run(s, time_step):
        system = build_visuomotor_diagram(s, time_step=time_step, truth_holds=holds if truth == "held" else None)
        if truth == "every":  # the same scenes as the other arm: is the settled scene covered?
            from drake_grasp.visuomotor.cost import true_grasps

            true_grasps([(p.model, p.X_WO) for p in system.placed], holds=holds)
        return simulate_trial(system).record.to_dict()

    try:
        rec = run(spec, None)  # MissingHoldTable first, before run_trial_record turns it into an error record
    except MissingHoldTable:
        return truth, spec.trial, None
    except Exception:
        rec = run_trial_record(spec, run)
    return truth, spec.trial, rec


def covered(specs, holds_dir, height="centre", objects=None):
    """{trial: (spec, object key)} of the specs whose scene objects all have hold tables (checked on
    the drawn scene)."""
    from drake_grasp.core.holds import MissingHoldTable
    from drake_grasp.visuomotor.cost import true_grasps
    from drake_grasp.visuomotor.holdtruth import HoldChecked
    from drake_grasp.visuomotor.trial import trial_scene

    h = HoldChecked(holds_dir, height=height)
    out = {}
    for s in specs:
        placed, _, _ = trial_scene(s)
        if objects and not {p.key for p in placed} & set(objects):
            continue
        try:
            true_grasps([(p.model, p.X_WO) for p in placed], holds=h)
        except MissingHoldTable:
            continue
        out[s.trial] = (s, placed[0].key)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--holds", required=True, help="the hold tables' folder")
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--motion-noise", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--height", choices=("centre", "executed"), default="centre",
                    help="the tables' grasp height (holds build --height)")
    ap.add_argument("--objects", nargs="+", default=None, metavar="KEY",
                    help="only the scenes with one of these objects (pool keys, e.g. drill@1)")
    ap.add_argument("--scene-objects", nargs="+", default=None, metavar="NAME",
                    help="draw every scene from these objects only (as experiment visuomotor --objects; e.g. drill)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if not Path(args.holds).is_dir():
        sys.exit(f"error: --holds {args.holds}: no such folder")
    from dataclasses import replace

    from drake_grasp.visuomotor.config import VisuomotorConfig
    from drake_grasp.visuomotor.trial import visuomotor_specs

    config = replace(VisuomotorConfig(), objects=tuple(args.scene_objects)) if args.scene_objects else None
    scenes = covered(visuomotor_specs("single", "oracle", args.trials, seed=0, motion_noise=args.motion_noise,
                                      config=config),
                     args.holds, args.height, args.objects)
    specs = [s for s, _ in scenes.values()]
    jobs = [(s, t) for s in specs for t in ("every", "held")]
    print(f"{len(specs)} of {args.trials} single scenes have hold tables; {len(jobs)} oracle trials", flush=True)
    t0 = time.perf_counter()
    recs = {"every": {}, "held": {}}
    uncovered = set()
    with mp.get_context("forkserver").Pool(args.workers, _init, (args.holds, args.height), maxtasksperchild=32) as pool:
        for k, (truth, trial, rec) in enumerate(pool.imap_unordered(_run, jobs), 1):
            if rec is None:
                uncovered.add(trial)
            else:
                recs[truth][trial] = rec
            sys.stderr.write(f"\r{k}/{len(jobs)} trials, {time.perf_counter() - t0:.0f} s   ")
    sys.stderr.write("\n")
    for rs in recs.values():  # a scene is compared only where both arms ran it
        for t in uncovered:
            rs.pop(t, None)
    summary = {"command": "python benchmarks/holds_oracle.py " + " ".join(argv if argv is not None else sys.argv[1:]),
               "scenes": len(specs) - len(uncovered), "settled_off_the_tables": sorted(uncovered), "truth": {}}
    for truth, rs in recs.items():
        per = {}
        for t, r in rs.items():
            obj = scenes[t][1]
            n, ok = per.get(obj, (0, 0))
            per[obj] = (n + 1, ok + bool(r.get("success")))
        summary["truth"][truth] = {"successes": sum(bool(r.get("success")) for r in rs.values()), "trials": len(rs),
                                   "errors": sum(str(r.get("failure")).startswith("error") for r in rs.values()),
                                   "per_object": {o: {"trials": n, "successes": ok} for o, (n, ok) in sorted(per.items())},
                                   "true_grasps_median": sorted(r.get("true_grasps", 0) for r in rs.values())[len(rs) // 2]}
    differ = [t for t in sorted(recs["every"]) if bool(recs["every"][t].get("success")) != bool(recs["held"].get(t, {}).get("success"))]
    summary["differ"] = [{"trial": t, "object": scenes[t][1],
                          "every": bool(recs["every"][t].get("success")), "held": bool(recs["held"][t].get("success"))}
                         for t in differ]
    wins = sum(1 for x in summary["differ"] if x["held"])
    losses = len(summary["differ"]) - wins
    summary["sign_test"] = {"held_only_wins": wins, "every_wins": losses, "p_two_sided": sign_test(wins, losses)}
    summary["wall_s"] = time.perf_counter() - t0
    out = Path(args.out or Path(__file__).with_name("holds_oracle" + ("_noise" if args.motion_noise else "") + ".json"))
    out.write_text(json.dumps(summary, indent=1) + "\n")
    print("| object | trials | every true grasp | held only |\n|---|---|---|---|")
    objs = sorted(summary["truth"]["every"]["per_object"])
    for o in objs:
        e, h = summary["truth"]["every"]["per_object"][o], summary["truth"]["held"]["per_object"].get(o, {"successes": 0})
        print(f"| {o} | {e['trials']} | {e['successes']} | {h['successes']} |")
    print(f"| all | {len(specs) - len(uncovered)} | {summary['truth']['every']['successes']} | {summary['truth']['held']['successes']} |")
    print(f"paired: held only wins {wins}, every true grasp wins {losses} (exact sign test, two-sided p = "
          f"{summary['sign_test']['p_two_sided']:.3f})")
    print(f"{len(differ)} trials differ; {len(uncovered)} scenes left out (an object settled off every tabled "
          f"orientation); written {out}")


if __name__ == "__main__":
    main()
