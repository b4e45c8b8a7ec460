"""Where a visuomotor trial's time goes: one control iteration's depth render and policy choice
against the physics of the same trial, in one run (ratios to the physics wall time, so the
comparison does not depend on the machine's load that day).

    python benchmarks/visuomotor_trial.py [--scenario single] [--trials 3] [--threads 1]

Prints per trial: wall time, physics wall time (Simulator.AdvanceTo), the policy's choices per
trial (one per image: network or detector) with their mean cost, a render's cost, and the
projected wall time of 400 trials on 2 workers.
"""

import argparse
import time

import numpy as np
import torch

from drake_grasp.visuomotor import trial as E
from drake_grasp.visuomotor.policies import build_policy


class TimedPolicy:
    """A policy whose choices are timed (the controller's whole choice for one image: the
    network's image part and all its offset batches, or the point-cloud detector's work)."""

    def __init__(self, policy, times: list):
        self.policy, self.times = policy, times
        self.needs_truth = policy.needs_truth

    def initial_state(self):
        return self.policy.initial_state()

    def choose(self, obs, memory, rng):
        t0 = time.perf_counter()
        out = self.policy.choose(obs, memory, rng)
        self.times.append(time.perf_counter() - t0)
        return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="single", choices=E.SCENARIOS)
    ap.add_argument("--method", default="ctr", choices=E.METHODS)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (campaign workers use 1)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = E.default_model() if args.method in E.NETWORK_METHODS else None
    walls = []
    print(f"{args.scenario} / {args.method}, {args.trials} trials, torch {args.threads} thread(s)")
    print(f"{'trial':>5}{'wall s':>8}{'physics s':>11}{'choices':>10}{'choice ms':>10}{'render ms':>10}{'choice/physics':>16}")
    for spec in E.visuomotor_specs(args.scenario, args.method, args.trials, seed=0):
        t_wall = time.perf_counter()
        probe = E.build_visuomotor_diagram(spec, model)
        choices = []
        policy = TimedPolicy(build_policy(spec.method, spec.policy, spec.iterations, model,
                                          E.CameraModel.from_sensor(probe.station.camera)), choices)
        system = E.build_visuomotor_diagram(spec, model, policy=policy)
        cam = system.station.diagram.GetOutputPort("camera.depth_image")
        ctx = system.station.diagram.GetMyContextFromRoot(system.context)
        r = []
        for k in range(10):  # a fresh render each time: move the clock so the noise is redrawn
            system.context.SetTime(k * 1e-3)
            t0 = time.perf_counter()
            cam.Eval(ctx)
            r.append(time.perf_counter() - t0)
        rec = E.simulate_trial(system, system.new_context(), t_wall=t_wall).record
        walls.append(rec.wall_s)
        print(f"{spec.trial:>5}{rec.wall_s:>8.2f}{rec.sim_wall_s:>11.2f}{len(choices):>10}"
              f"{1000 * np.mean(choices or [0]):>10.2f}{1000 * np.median(r):>10.2f}"
              f"{float(np.sum(choices)) / rec.sim_wall_s:>16.3f}", flush=True)
    print(f"projected: 400 trials on 2 workers = {400 * np.mean(walls) / 2 / 60:.1f} min "
          f"(mean {np.mean(walls):.2f} s per trial)")


if __name__ == "__main__":
    main()
