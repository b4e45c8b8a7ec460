"""Where a visuomotor trial's time goes: one control iteration's depth render and network call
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="single", choices=E.SCENARIOS)
    ap.add_argument("--method", default="ctr", choices=E.METHODS)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (campaign workers use 1)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = E.default_model() if args.method in ("ctr", "reg", "reg+ctr") else None

    # Time the two per-iteration costs directly, on the trial's own systems.
    from drake_grasp.visuomotor import controller as vm

    calls = {"net": [], "render": []}
    # a policy call is the controller's whole choice for one image: the network's image part (once
    # per image) and all its offset batches, or the point-cloud detector's work
    originals = {cls: cls.__call__ for cls in (vm.CommittedPolicy, vm.OneShotPolicy)}

    def timed(call):
        def f(self, *a):
            t0 = time.perf_counter()
            out = call(self, *a)
            calls["net"].append(time.perf_counter() - t0)
            return out

        return f

    for cls, call in originals.items():
        cls.__call__ = timed(call)
    walls = []
    print(f"{args.scenario} / {args.method}, {args.trials} trials, torch {args.threads} thread(s)")
    print(f"{'trial':>5}{'wall s':>8}{'physics s':>11}{'choices':>10}{'choice ms':>10}{'render ms':>10}{'choice/physics':>16}")
    for spec in E.visuomotor_specs(args.scenario, args.method, args.trials, seed=0):
        calls["net"].clear()
        system = E.build_visuomotor_diagram(spec, model)
        cam = system.station.diagram.GetOutputPort("camera.depth_image")
        ctx = system.station.diagram.GetMyContextFromRoot(system.context)
        r = []
        for k in range(10):  # a fresh render each time: move the clock so the noise is redrawn
            system.context.SetTime(k * 1e-3)
            t0 = time.perf_counter()
            cam.Eval(ctx)
            r.append(time.perf_counter() - t0)
        calls["net"].clear()
        rec = E.run_visuomotor_trial(spec, model)
        net_s = float(np.sum(calls["net"]))
        walls.append(rec["wall_s"])
        print(f"{spec.trial:>5}{rec['wall_s']:>8.2f}{rec['sim_wall_s']:>11.2f}{len(calls['net']):>10}"
              f"{1000 * np.mean(calls['net'] or [0]):>10.2f}{1000 * np.median(r):>10.2f}"
              f"{net_s / rec['sim_wall_s']:>16.3f}", flush=True)
    for cls, call in originals.items():
        cls.__call__ = call
    print(f"projected: 400 trials on 2 workers = {400 * np.mean(walls) / 2 / 60:.1f} min "
          f"(mean {np.mean(walls):.2f} s per trial)")


if __name__ == "__main__":
    main()
