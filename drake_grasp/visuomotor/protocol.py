"""The visuomotor protocol: every scenario x method x motion-noise campaign into one resumable
results folder, then the histograms and the success table (`drake-grasp plot`).

    python -m drake_grasp.visuomotor.protocol --trials 400 --workers 2 --out runs/visuomotor
    python -m drake_grasp.visuomotor.protocol --trials 100 --scenarios single --methods ctr reg
    python -m drake_grasp.visuomotor.protocol --config study.yaml --out runs/study
    python -m drake_grasp.visuomotor.protocol --methods gpd --reuse results/visuomotor_holds --out runs/new

--config: a VisuomotorConfig YAML file (config.py) whose controller, policy and noise model every
campaign runs with (its scenario, method and motion noise are those of the loops here). Re-running
continues where it stopped (finished trials are kept in OUT/results.sqlite). Prints one line per
campaign: success rate [95 % Wilson], mean final distance, wall time.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.paths import DEFAULT_PAIR_TEXT
from drake_grasp.core.store import Interrupted
from drake_grasp.visuomotor.config import METHODS, NETWORK_METHODS, SCENARIOS, load_config
from drake_grasp.visuomotor.report import make_report
from drake_grasp.visuomotor.trial import run_campaign, summarise, visuomotor_specs


def main(argv=None) -> int:
    """Runs the protocol; Ctrl-C or SIGTERM stops it with one line saying what is kept (exit 130)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="a VisuomotorConfig YAML file (default: the defaults)")
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    ap.add_argument("--methods", nargs="+", default=["ctr", "reg", "reg+ctr", "gpd"], choices=METHODS)
    ap.add_argument("--noise", nargs="+", default=["off", "on"], choices=["off", "on"])
    ap.add_argument("--iterations", type=int, default=None, help="default: the config's (75)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--executor", choices=("local", "ray"), default="local",
                    help="ray: every campaign's trials as Ray tasks (docs/cluster.md)")
    ap.add_argument("--address", default=None, help="with --executor ray: the cluster (default RAY_ADDRESS, else local)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/visuomotor")
    ap.add_argument("--weights", nargs="+", default=None,
                    help=f"the network methods' weights (default: the config's, else {DEFAULT_PAIR_TEXT}; "
                         "several: combined by policy.ensemble)")
    ap.add_argument("--retry-errors", action="store_true",
                    help="run the stored trials whose record is an error again (RETRY_TIME_STEP)")
    ap.add_argument("--reuse", nargs="+", default=[], metavar="DIR",
                    help="results folders to copy a campaign's trials from where they ran it with the same config")
    args = ap.parse_args(argv)
    try:  # every check before the first trial: the config file, then every campaign's specs (weights)
        config = load_config(args.config, iterations=args.iterations)
        campaigns = _campaigns(args, config)
    except OSError as e:
        print(f"error: --config {args.config}: {e.strerror or e}", file=sys.stderr)
        return 2
    except ValueError as e:  # the message names the file (config or weights) and the problem
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        _run(args, campaigns)
    except Interrupted as e:  # the protocol always resumes: no --resume flag to name
        print(f"interrupted: {e.stored} of {e.total} trials of {e.campaign} are stored in {e.out}; "
              "rerun the same command to go on (finished trials and campaigns are kept)", file=sys.stderr)
        return 130
    except DrakeGraspError as e:  # a refused results folder or weights file: one line
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


def _campaigns(args, config) -> list:
    """(scenario, method, noise, specs) of every campaign asked for, in the order they run."""
    out = []
    for sc in args.scenarios:
        for noise in args.noise:
            for m in args.methods:
                net = m in NETWORK_METHODS
                specs = visuomotor_specs(sc, m, args.trials, args.seed, config.iterations, noise == "on",
                                         args.weights if net else None,
                                         config=config if net else replace(config, weights=()))
                out.append((sc, m, noise, specs))
    return out


def _run(args, campaigns) -> None:
    for sc, m, noise, specs in campaigns:
        t0 = time.perf_counter()
        recs = run_campaign(specs, args.out, workers=args.workers, resume=True, retry_errors=args.retry_errors,
                            reuse=args.reuse, executor=args.executor, address=args.address)
        s = summarise(recs)
        lo, hi = s["success_rate_ci95"]
        print(f"{sc:<15}{m:<8} noise {noise:<4} {s['successes']:>4}/{s['trials']:<4} "
              f"{100 * s['success_rate']:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]  final distance "
              f"{100 * (s['mean_final_distance_m'] or 0):.2f} cm  errors {s['errors']}  retried {s['physics_retries']}  "
              f"{(time.perf_counter() - t0) / 60:.1f} min", flush=True)
    print("\n".join(make_report(args.out)["files"]))


if __name__ == "__main__":
    sys.exit(main())
