"""Ground-truth picks (grasps from the known geometry) of every catalogue object and pose:
success, completion, slip in the hand and real-time factor per trial.

    python benchmarks/pick_catalogue.py [--seeds 0 1] [--time-step 0.01]
"""

import argparse

from drake_grasp.niryo.pick import run_pick
from drake_grasp.core.objects import CATALOGUE
from drake_grasp.core.scenario import scenario_for_object


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--time-step", type=float, default=0.01)
    args = ap.parse_args(argv)
    print(f"{'object':<10}{'pose':<15}{'seed':>5}{'success':>9}{'complete':>10}{'slip mm':>9}{'x real':>8}")
    n = ok = 0
    for name, model in CATALOGUE.items():
        for k in range(len(model.rest_poses)):
            for seed in args.seeds:
                s = scenario_for_object(name, k, seed, jitter_m=0.003, jitter_deg=3.0)
                s.camera.enabled = False
                s.plant.time_step = args.time_step
                r = run_pick(name, scenario=s)
                n += 1
                ok += r.completed
                slip = "-" if r.slip_mm is None else f"{r.slip_mm:.2f}"
                print(f"{name:<10}{r.pose:<15}{seed:>5}{str(r.success):>9}{str(r.completed):>10}{slip:>9}"
                      f"{r.sim_time_s / r.wall_time_s:>8.1f}", flush=True)
    print(f"{ok}/{n} picks completed")


if __name__ == "__main__":
    main()
