"""The grasp's close on the same scenes: reruns chosen trials of a stored campaign with the close's
speed and the gripper's pre-shape set, and prints which were held and how the others failed. The
approach is the same trial for trial whatever the close does, so variants compare scene by scene.

    python -m drake_grasp.visuomotor.analysis.close --trials failed --store results/visuomotor_holds --speed 0 --preshape open
    python -m drake_grasp.visuomotor.analysis.close --trials 19,34,37 --speed 0.075

--trials failed: the failed trials of that campaign in --store. --speed 0: a step (controller
version 2); --preshape open: fully open (version 2). Everything else is the stored campaign's config.
"""

from __future__ import annotations

import multiprocessing as mp
from collections import Counter

from drake_grasp.visuomotor.analysis.replay import replay_parser, replay_specs, stored_trials
from drake_grasp.visuomotor.config import ControllerConfig
from drake_grasp.visuomotor.trial import failure_kind, run_trial_record


def _run(spec):
    # torch in the workers only: one thread each (the pool is the parallelism)
    import torch

    torch.set_num_threads(1)
    r = run_trial_record(spec)
    return spec.trial, bool(r.get("success")), failure_kind(r)


def main(argv=None):
    ap = replay_parser(__doc__)
    ap.add_argument("--speed", type=float, default=None,
                    help=f"m/s a finger; 0: a step (default: the stored campaign's, {ControllerConfig.close_speed_m_s})")
    ap.add_argument("--preshape", default=None, choices=["adaptive", "open"],
                    help="the gripper's opening for the descent (default: the stored campaign's)")
    args = ap.parse_args(argv)
    overrides = {}
    if args.speed is not None:
        overrides["controller.close_speed_m_s"] = args.speed
    if args.preshape is not None:
        overrides["controller.preshape"] = args.preshape
    specs = replay_specs(args, "ctr", overrides)
    trials, _ = stored_trials(args.store, args.scenario, args.motion_noise, args.trials)
    with mp.get_context("spawn").Pool(args.workers) as pool:
        out = sorted(pool.imap_unordered(_run, [specs[t] for t in trials]))
    held = [t for t, ok, _ in out if ok]
    c = specs[0].controller
    print(f"{args.scenario} ctr noise {'on' if args.motion_noise else 'off'}, close speed {c.close_speed_m_s or 'step'}, "
          f"pre-shape {c.preshape}: held {len(held)} of {len(out)}: {held}")
    print("failures:", dict(Counter(k for _, ok, k in out if not ok)))


if __name__ == "__main__":
    main()
