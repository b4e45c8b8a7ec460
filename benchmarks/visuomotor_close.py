"""The grasp's close on the same scenes: reruns chosen trials of a campaign with the close's speed,
the gripper's pre-shape and the grasp motion's smoothing set, and prints which were held and how
the others failed. The approach is the same trial for trial whatever the close does, so variants
compare scene by scene.

    python benchmarks/visuomotor_close.py --trials failed --store results/visuomotor --weights models/costtogo.pt --speed 0 --preshape open
    python benchmarks/visuomotor_close.py --trials 19,34,37 --speed 0.075
    python benchmarks/visuomotor_close.py --store results/visuomotor_ens --motion-noise --smooth descend lift
    python benchmarks/visuomotor_close.py --store results/visuomotor_ens --motion-noise --centring 0.015
    python benchmarks/visuomotor_close.py --scenario single --store results/visuomotor_m2h --weights models/costtogo.pt models/costtogo_m2h.pt --finger-clearance 0.003

--trials failed: the failed trials of that campaign in --store. --speed 0: a step (controller
version 2); --preshape open: fully open (version 2). Records now carry `gripper_q_closed`, so a
version-2 rerun tells the drops in the lift from the closes on nothing that its stored records
lump together.
"""

import argparse
import json
import multiprocessing as mp
import sqlite3
import sys
from collections import Counter

from drake_grasp.visuomotor import controller as V
from drake_grasp.visuomotor import trial as E


def _run(args):
    spec, speed, preshape, smooth, centring, finger_clearance = args
    import torch

    torch.set_num_threads(1)
    V.CLOSE_SPEED, V.PRESHAPE_HALF_OPEN, V.SMOOTH_PHASES, V.STOP_CENTRING = speed, preshape, smooth, centring
    V.FINGER_CLEARANCE = finger_clearance
    r = E.run_trial_record(spec)
    return spec.trial, bool(r.get("success")), E.failure_kind(r)


def stored_trials(store, scenario: str, motion_noise: bool, which: str) -> tuple[list[int], dict]:
    """The trial numbers `which` names ('failed': the failed ones of the stored ctr campaign; or a
    comma-separated list) and the stored records by trial number."""
    camp = E.campaign_name(scenario, "ctr", motion_noise)
    with sqlite3.connect(f"{store}/results.sqlite") as con:
        recs = {r["trial"]: r for r in (json.loads(x[0]) for x in
                                         con.execute("select record from trials where campaign=?", (camp,)))}
    if which != "failed":
        return [int(t) for t in which.split(",")], recs
    if not recs:
        raise SystemExit(f"error: no trials of campaign {camp!r} in {store}/results.sqlite")
    return sorted(t for t, r in recs.items() if not r.get("success")), recs


def replay_parser(doc: str, store: str) -> argparse.ArgumentParser:
    """The arguments of a benchmark that reruns stored ctr trials: which campaign, which trials, the
    network(s) and the workers."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--scenario", default="clutter", choices=E.SCENARIOS)
    ap.add_argument("--motion-noise", action="store_true")
    ap.add_argument("--trials", default="failed", help="'failed' or a comma-separated list of trial numbers")
    ap.add_argument("--store", default=store, help="where --trials failed reads the campaign")
    ap.add_argument("--weights", nargs="+", default=None,
                    help="the network(s) driving the loop (default: those in models/ that drove the stored "
                         "campaign, by the SHA-256s its config records)")
    ap.add_argument("--workers", type=int, default=2)
    return ap


def replay_weights(args, method: str = "ctr") -> list[str] | None:
    """The weights a replay of `args.store`'s campaign runs with: --weights, or (none given) those
    that drove the stored campaign. Other weights than the stored ones change the approach, so the
    replay is not the stored trials': said on stderr."""
    camp = E.campaign_name(args.scenario, method, args.motion_noise)
    try:
        stored = E.stored_campaign_weights(args.store, camp)
    except ValueError as e:
        if args.weights:
            return args.weights
        raise SystemExit(f"error: {e}") from None
    if not args.weights:
        return stored
    if stored is not None and [E.weights_sha256(w) for w in args.weights] != [E.weights_sha256(w) for w in stored]:
        sys.stderr.write(f"note: {camp} in {args.store} was driven by {', '.join(stored)}; with --weights "
                         f"{' '.join(args.weights)} the approach differs, so these are not the stored trials\n")
    return args.weights


def main(argv=None):
    ap = replay_parser(__doc__, "results/visuomotor")
    ap.add_argument("--speed", type=float, default=V.CLOSE_SPEED, help="m/s a finger; 0: a step")
    ap.add_argument("--preshape", default="adaptive", choices=["adaptive", "open"])
    ap.add_argument("--smooth", nargs="*", default=[], choices=["descend", "lift"],
                    help="phases whose TCP target moves continuously (control.visuomotor.SMOOTH_PHASES; default none)")
    ap.add_argument("--centring", type=float, default=V.STOP_CENTRING,
                    help="m: the stop's centring limit (control.visuomotor.STOP_CENTRING; 0: off)")
    ap.add_argument("--finger-clearance", type=float, default=V.FINGER_CLEARANCE,
                    help="m: the descent stops with the fingers this far above what the last image shows under "
                         "them (control.visuomotor.FINGER_CLEARANCE; default off)")
    args = ap.parse_args(argv)
    specs = E.visuomotor_specs(args.scenario, "ctr", 400, motion_noise=args.motion_noise, weights=replay_weights(args))
    trials, _ = stored_trials(args.store, args.scenario, args.motion_noise, args.trials)
    jobs = [(specs[t], args.speed or None, None if args.preshape == "open" else "adaptive", tuple(args.smooth),
             args.centring, args.finger_clearance) for t in trials]
    with mp.get_context("fork").Pool(args.workers) as pool:  # forked: the settings reach the workers
        out = sorted(pool.imap_unordered(_run, jobs))
    held = [t for t, ok, _ in out if ok]
    print(f"{args.scenario} ctr noise {'on' if args.motion_noise else 'off'}, close speed {args.speed or 'step'}, "
          f"pre-shape {args.preshape}, smooth {', '.join(args.smooth) or 'none'}, centring {args.centring or 'off'}, "
          f"finger clearance {'off' if args.finger_clearance is None else args.finger_clearance}: held {len(held)} of {len(out)}: {held}")
    print("failures:", dict(Counter(k for _, ok, k in out if not ok)))


if __name__ == "__main__":
    main()
