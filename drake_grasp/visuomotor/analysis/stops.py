"""Where the hand stopped: reruns chosen trials of a stored campaign up to the end of the approach
and prints the final hand pose's error to the closest true grasp, split in that grasp's axes
(across its closing axis, along it, yaw), with the object it belongs to, and the networks'
predicted cost of the hand's own pose in the last image of the approach. The approach of a trial is
the same whatever follows it, so this reads the failures of a stored campaign without grasping again.

    python -m drake_grasp.visuomotor.analysis.stops --store results/visuomotor_holds --trials failed
    python -m drake_grasp.visuomotor.analysis.stops --trials 19,34 --weights models/costtogo.pt

--trials failed: the failed trials of the campaign in --store; --weights: the network(s) that drive
the loop (default: the files in models/ that drove the stored campaign, by the SHA-256s its config
records; others change the approach, and a note says so). --holds DIR (hold tables, `drake-grasp
holds build visuomotor`): also whether that closest true grasp held in the gripper-only physics
test, and the distance to the closest one that held (--hold-height: which tables, default executed).
An object that settled more than 5 degrees from every tabled orientation has no table: a stop whose
closest true grasp is on it is reported without a hold, and its grasps are left out of "closest held".

    python -m drake_grasp.visuomotor.analysis.stops --store results/visuomotor_holds --scenario single --trials all --object drill@1 --holds results/holds
"""

from __future__ import annotations

import functools
import math
import multiprocessing as mp

import numpy as np

from drake_grasp.visuomotor.analysis.replay import replay_parser, replay_specs, stored_trials
from drake_grasp.visuomotor.cost import hand_distance, object_grasps, true_grasps, wrap_half_turn
from drake_grasp.visuomotor.holdtruth import HoldChecked
from drake_grasp.visuomotor.policies import network_cost
from drake_grasp.visuomotor.trial import build_visuomotor_diagram, default_model, failure_kind, simulate_trial


class _TabledOnly:
    """HoldChecked for a scene whose objects may have settled away from every tabled orientation: such an
    object's grasps count as not held (so the closest held grasp is among the tabled objects) and its name is
    kept in `untabled`, so a stop whose closest true grasp is on it is reported as unknown, not as not held."""

    def __init__(self, checked: HoldChecked):
        self.checked, self.untabled = checked, set()

    def mask(self, model, X_WO) -> np.ndarray:
        from drake_grasp.core.holds import MissingHoldTable

        try:
            return self.checked.mask(model, X_WO)
        except MissingHoldTable:
            self.untabled.add(model.name)
            return np.zeros(len(object_grasps(model, self.checked.n_samples)), dtype=bool)


def stop_error(spec, holds_dir=None, hold_height: str = "executed") -> tuple[int, dict | None]:
    """The trial's stop against the closest true grasp of the scene then (None: no true grasp left);
    with holds_dir, whether that grasp held and the distance to the closest that did."""
    # torch in the workers only: one thread each (the pool is the parallelism)
    import torch

    torch.set_num_threads(1)
    last = []
    model = default_model(spec.weights, spec.policy.ensemble)
    system = build_visuomotor_diagram(spec, model, observe=last.append)
    stop = simulate_trial(system, approach_only=True).stop
    G = stop.truth
    held, untabled = None, set()
    if holds_dir is not None:  # the scene where the approach ended, as stop.truth was taken
        tabled = _TabledOnly(HoldChecked(holds_dir, height=hold_height))
        held = true_grasps(system.scene_now(system.context), holds=tabled).poses
        untabled = tabled.untabled
    if len(G) == 0:
        return spec.trial, None
    h = stop.hand
    d = hand_distance(h[None], G.poses)[0]
    k = int(np.argmin(d))
    g = G.poses[k]
    if system.placed[G.object_index[k]].model.name in untabled:
        held = None  # the closest true grasp's object has no table in its settled pose: said as "-"
    e = h[:2] - g[:2]
    a = np.array([math.cos(g[2]), math.sin(g[2])])
    # the cost of staying put in the last image the policy was given
    predicted = float(network_cost(model, last[-1].depth)(np.zeros((1, 3)))[0]) if last else float("nan")
    hold = {}
    if held is not None:
        hold = {"closest_held": bool(len(held) and np.min(np.abs(held - g).sum(axis=1)) < 1e-9),
                "held_distance_m": float(hand_distance(h[None], held)[0].min()) if len(held) else float("nan")}
    return spec.trial, {**hold, "distance_m": float(d[k]), "across_m": float(a[0] * e[1] - a[1] * e[0]),
                        "along_m": float(e @ a), "yaw_deg": math.degrees(float(wrap_half_turn(h[2] - g[2]))),
                        "object": system.placed[G.object_index[k]].model.name, "width_m": float(G.width[k]),
                        "predicted_m": predicted}


def main(argv=None):
    ap = replay_parser(__doc__)
    ap.add_argument("--holds", default=None, metavar="DIR", help="hold tables: did the closest true grasp hold?")
    ap.add_argument("--hold-height", choices=("executed", "centre"), default="executed",
                    help="with --holds: which tables (holds build --height; default executed, as dataset --holds)")
    ap.add_argument("--object", default=None, metavar="KEY", help="only the stored trials with this object in "
                    "their scene (a pool key, e.g. drill@1)")
    args = ap.parse_args(argv)
    specs = replay_specs(args, "ctr")
    trials, recs = stored_trials(args.store, args.scenario, args.motion_noise, args.trials)
    if args.object:
        trials = [t for t in trials if args.object in recs.get(t, {}).get("objects", ())]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        out = sorted(pool.imap_unordered(functools.partial(stop_error, holds_dir=args.holds, hold_height=args.hold_height), [specs[t] for t in trials]))
    print(f"{'trial':>5} {'stored outcome':<18} {'distance':>8} {'across':>7} {'along':>7} {'yaw':>5} {'predicted':>9}  object")
    for t, o in out:
        kind = "held" if recs.get(t, {}).get("success") else (failure_kind(recs[t]) if t in recs else "-")
        if o is None:
            print(f"{t:>5} {kind:<18} no true grasp left")
            continue
        print(f"{t:>5} {kind:<18} {o['distance_m'] * 100:6.1f}cm {o['across_m'] * 100:+6.1f} {o['along_m'] * 100:+6.1f} "
              f"{o['yaw_deg']:+5.0f} {o['predicted_m'] * 100:7.1f}cm  {o['object']} (width {o['width_m'] * 100:.1f} cm)"
              + (f"; closest {'held' if o['closest_held'] else 'did not hold'}, closest held "
                 f"{o['held_distance_m'] * 100:.1f} cm" if "closest_held" in o else ""))
    far = [o for _, o in out if o is not None]
    print(f"{len(far)} stops: across > 1 cm in {sum(abs(o['across_m']) > 0.01 for o in far)}, "
          f"yaw > 20 deg in {sum(abs(o['yaw_deg']) > 20 for o in far)}, along > 1.5 cm in "
          f"{sum(abs(o['along_m']) > 0.015 for o in far)}")
    print(f"median distance {np.median([o['distance_m'] for o in far]) * 100:.1f} cm, median predicted cost of "
          f"the hand's pose in the last image {np.nanmedian([o['predicted_m'] for o in far]) * 100:.1f} cm")
    tabled = [(t, o) for t, o in out if o is not None and "closest_held" in o]
    if args.holds and tabled:
        failed = {t for t, _ in tabled if t in recs and not recs[t].get("success")}
        at_held = [t for t, o in tabled if o["closest_held"]]
        at_not = [t for t, o in tabled if not o["closest_held"]]
        print(f"the closest true grasp held in the gripper-only test at {len(at_held)} of the {len(tabled)} stops "
              f"whose objects have hold tables; stored failures: {len(failed & set(at_held))} of the {len(at_held)} "
              f"stops at a grasp that held, {len(failed & set(at_not))} of the {len(at_not)} at one that did not")


if __name__ == "__main__":
    main()
