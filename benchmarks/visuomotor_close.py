"""The grasp's close on the same scenes: reruns chosen trials of a campaign with the close's speed
and the gripper's pre-shape set, and prints which were held and how the others failed. The
approach is the same trial for trial whatever the close does, so variants compare scene by scene.

    python benchmarks/visuomotor_close.py --trials failed --store results/visuomotor --speed 0 --preshape open
    python benchmarks/visuomotor_close.py --trials 19,34,37 --speed 0.075

--trials failed: the failed trials of that campaign in --store. --speed 0: a step (controller
version 2); --preshape open: fully open (version 2). Records now carry `gripper_q_closed`, so a
version-2 rerun tells the drops in the lift from the closes on nothing that its stored records
lump together.
"""

import argparse
import json
import multiprocessing as mp
import sqlite3
from collections import Counter

from drake_grasp.control import visuomotor as V
from drake_grasp.experiments import visuomotor as E


def _run(args):
    spec, speed, preshape = args
    import torch

    torch.set_num_threads(1)
    V.CLOSE_SPEED, V.PRESHAPE_HALF_OPEN = speed, preshape
    r = E.run_trial_record(spec)
    return spec.trial, bool(r.get("success")), E.failure_kind(r)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="clutter", choices=E.SCENARIOS)
    ap.add_argument("--motion-noise", action="store_true")
    ap.add_argument("--trials", default="failed", help="'failed' or a comma-separated list of trial numbers")
    ap.add_argument("--store", default="results/visuomotor", help="where --trials failed reads the campaign")
    ap.add_argument("--speed", type=float, default=V.CLOSE_SPEED, help="m/s a finger; 0: a step")
    ap.add_argument("--preshape", default="adaptive", choices=["adaptive", "open"])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    specs = E.visuomotor_specs(args.scenario, "ctr", 400, motion_noise=args.motion_noise)
    if args.trials == "failed":
        camp = E.campaign_name(args.scenario, "ctr", args.motion_noise)
        with sqlite3.connect(f"{args.store}/results.sqlite") as con:
            recs = [json.loads(r[0]) for r in con.execute("select record from trials where campaign=?", (camp,))]
        if not recs:
            raise SystemExit(f"error: no trials of campaign {camp!r} in {args.store}/results.sqlite")
        trials = sorted(r["trial"] for r in recs if not r.get("success"))
    else:
        trials = [int(t) for t in args.trials.split(",")]
    jobs = [(specs[t], args.speed or None, None if args.preshape == "open" else "adaptive") for t in trials]
    with mp.get_context("fork").Pool(args.workers) as pool:  # forked: the settings reach the workers
        out = sorted(pool.imap_unordered(_run, jobs))
    held = [t for t, ok, _ in out if ok]
    print(f"{args.scenario} ctr noise {'on' if args.motion_noise else 'off'}, close speed {args.speed or 'step'}, "
          f"pre-shape {args.preshape}: held {len(held)} of {len(out)}: {held}")
    print("failures:", dict(Counter(k for _, ok, k in out if not ok)))


if __name__ == "__main__":
    main()
