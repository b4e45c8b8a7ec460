"""Where the hand stopped: reruns chosen trials of a campaign up to the end of the approach and
prints the final hand pose's error to the closest true grasp, split in that grasp's axes (across
its closing axis, along it, yaw), with the object it belongs to, and the networks' predicted cost
of the hand's own pose in the last image of the approach (network methods). The approach of a trial is the
same whatever follows it, so this reads the failures of a stored campaign without grasping again.

    python benchmarks/visuomotor_stops.py --store results/visuomotor_v3 --trials failed
    python benchmarks/visuomotor_stops.py --store results/visuomotor_ens --trials 19,34 --weights models/costtogo.pt
    python benchmarks/visuomotor_stops.py --store results/visuomotor_ens --motion-noise

--trials failed: the failed trials of the campaign in --store; --weights: the network(s) that drive
the loop (default: the files in models/ that drove the stored campaign, by the SHA-256s its config
records; others change the approach, and a note says so).
"""

import math
import multiprocessing as mp

import numpy as np

from drake_grasp.visuomotor import controller as V
from drake_grasp.visuomotor import trial as E
from drake_grasp.visuomotor import cost as C
from visuomotor_close import replay_parser, replay_weights, stored_trials  # the benchmarks' folder is on the path

_SEEN = {}


def _run(args):
    spec = args
    import torch

    torch.set_num_threads(1)
    true_grasps, actual_hand = C.true_grasps, E._actual_hand

    def seen_grasps(scene, *a, **k):  # the last call is the scene as the approach ends
        _SEEN["grasps"], _SEEN["names"] = true_grasps(scene, *a, **k), [m.name for m, _ in scene]
        return _SEEN["grasps"]

    def seen_hand(station, context):
        _SEEN["hand"] = actual_hand(station, context)
        return _SEEN["hand"]

    cost_fn = V.NetworkPolicy.cost_fn

    def seen_cost_fn(self, depth, hand):  # the last call is the last image of the approach
        raw = cost_fn(self, depth, hand)
        _SEEN["predicted"] = float(raw(np.zeros((1, 3)))[0])
        return raw

    C.true_grasps, E._actual_hand = seen_grasps, seen_hand  # forked workers: only they see this
    V.NetworkPolicy.cost_fn = seen_cost_fn
    E.run_visuomotor_trial(spec, approach_only=True)
    h, G = _SEEN["hand"], _SEEN["grasps"]
    if len(G) == 0:
        return spec.trial, None
    d = C.hand_distance(h[None], G.poses)[0]
    k = int(np.argmin(d))
    g = G.poses[k]
    e = h[:2] - g[:2]
    a = np.array([math.cos(g[2]), math.sin(g[2])])
    return spec.trial, {"distance_m": float(d[k]), "across_m": float(a[0] * e[1] - a[1] * e[0]),
                        "along_m": float(e @ a), "yaw_deg": math.degrees(float(C.wrap_half_turn(h[2] - g[2]))),
                        "object": _SEEN["names"][G.object_index[k]], "width_m": float(G.width[k]),
                        "predicted_m": _SEEN.get("predicted", float("nan"))}


def main(argv=None):
    ap = replay_parser(__doc__, "results/visuomotor_ens")
    args = ap.parse_args(argv)
    args.weights = replay_weights(args)
    specs = E.visuomotor_specs(args.scenario, "ctr", 400, motion_noise=args.motion_noise, weights=args.weights)
    trials, recs = stored_trials(args.store, args.scenario, args.motion_noise, args.trials)
    with mp.get_context("fork").Pool(args.workers) as pool:
        out = sorted(pool.imap_unordered(_run, [specs[t] for t in trials]))
    print(f"{'trial':>5} {'stored outcome':<18} {'distance':>8} {'across':>7} {'along':>7} {'yaw':>5} {'predicted':>9}  object")
    for t, o in out:
        kind = "held" if recs.get(t, {}).get("success") else (E.failure_kind(recs[t]) if t in recs else "-")
        if o is None:
            print(f"{t:>5} {kind:<18} no true grasp left")
            continue
        print(f"{t:>5} {kind:<18} {o['distance_m'] * 100:6.1f}cm {o['across_m'] * 100:+6.1f} {o['along_m'] * 100:+6.1f} "
              f"{o['yaw_deg']:+5.0f} {o['predicted_m'] * 100:7.1f}cm  {o['object']} (width {o['width_m'] * 100:.1f} cm)")
    far = [o for _, o in out if o is not None]
    print(f"{len(far)} stops: across > 1 cm in {sum(abs(o['across_m']) > 0.01 for o in far)}, "
          f"yaw > 20 deg in {sum(abs(o['yaw_deg']) > 20 for o in far)}, along > 1.5 cm in "
          f"{sum(abs(o['along_m']) > 0.015 for o in far)}")
    print(f"median distance {np.median([o['distance_m'] for o in far]) * 100:.1f} cm, median predicted cost of "
          f"the hand's pose in the last image {np.nanmedian([o['predicted_m'] for o in far]) * 100:.1f} cm")


if __name__ == "__main__":
    main()
