"""Real-time rate of a full pick trial (simulated seconds per wall second) at several time steps.

    python benchmarks/pick_realtime.py [--objects cube sphere] [--steps 0.002 0.005 0.01]

All rows are measured in this one run; the ratio column is against the first time step given, so
the comparison does not depend on how fast this machine is today.
"""

import argparse
import time

from drake_grasp.niryo.pick import run_pick
from drake_grasp.core.scenario import scenario_for_object


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=["cube", "cylinder", "sphere", "banana", "drill"])
    ap.add_argument("--steps", nargs="+", type=float, default=[0.005, 0.002, 0.01])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    print(f"{'object':<10}{'step ms':>8}{'sim s':>8}{'wall s':>8}{'x real':>8}{'vs base':>9}"
          f"{'success':>9}{'complete':>10}{'slip mm':>9}")
    for name in args.objects:
        base = None
        for dt in args.steps:
            s = scenario_for_object(name, 0, args.seed, jitter_m=0.003, jitter_deg=3.0)
            s.camera.enabled = False
            s.plant.time_step = dt
            t0 = time.perf_counter()
            r = run_pick(name, scenario=s)
            wall = time.perf_counter() - t0  # includes building the diagram, as a user sees it
            rate = r.sim_time_s / wall
            base = base or rate
            slip = "-" if r.slip_mm is None else f"{r.slip_mm:.2f}"
            print(f"{name:<10}{dt * 1000:>8.1f}{r.sim_time_s:>8.1f}{wall:>8.1f}{rate:>8.2f}{rate / base:>9.2f}"
                  f"{str(r.success):>9}{str(r.completed):>10}{slip:>9}", flush=True)


if __name__ == "__main__":
    main()
