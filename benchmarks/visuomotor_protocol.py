"""The visuomotor protocol: every scenario x method x motion-noise campaign into one resumable
results folder, then the histograms and the success table (`drake-grasp plot`).

    python benchmarks/visuomotor_protocol.py --trials 400 --workers 2 --out runs/visuomotor
    python benchmarks/visuomotor_protocol.py --trials 100 --scenarios single --methods ctr reg
    python benchmarks/visuomotor_protocol.py --methods gpd --reuse results/visuomotor_ens --out runs/new

Re-running continues where it stopped (finished trials are kept in OUT/results.sqlite). Prints one
line per campaign: success rate [95 % Wilson], mean final distance, wall time.
"""

import argparse
import time

from drake_grasp.visuomotor import trial as E


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--scenarios", nargs="+", default=list(E.SCENARIOS), choices=E.SCENARIOS)
    ap.add_argument("--methods", nargs="+", default=["ctr", "reg", "reg+ctr", "gpd"], choices=E.METHODS)
    ap.add_argument("--noise", nargs="+", default=["off", "on"], choices=["off", "on"])
    ap.add_argument("--iterations", type=int, default=75)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/visuomotor")
    ap.add_argument("--weights", nargs="+", default=None,
                    help="the network methods' weights (default models/costtogo.pt and models/costtogo_m2h2.pt; several: the larger prediction, control.visuomotor.ENSEMBLE)")
    ap.add_argument("--retry-errors", action="store_true",
                    help="run the stored trials whose record is an error again (RETRY_TIME_STEP)")
    ap.add_argument("--reuse", nargs="+", default=[], metavar="DIR",
                    help="results folders to copy a campaign's trials from where they ran it with the same config "
                         "(gpd's names no network: the rows of a folder run with other weights)")
    args = ap.parse_args(argv)
    for sc in args.scenarios:
        for noise in args.noise:
            for m in args.methods:
                specs = E.visuomotor_specs(sc, m, args.trials, args.seed, args.iterations, noise == "on",
                                           args.weights if m in E.NETWORK_METHODS else None)
                t0 = time.perf_counter()
                recs = E.run_campaign(specs, args.out, workers=args.workers, resume=True, retry_errors=args.retry_errors,
                                      reuse=args.reuse)
                s = E.summarise(recs)
                lo, hi = s["success_rate_ci95"]
                print(f"{sc:<15}{m:<8} noise {noise:<4} {s['successes']:>4}/{s['trials']:<4} "
                      f"{100 * s['success_rate']:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]  final distance "
                      f"{100 * (s['mean_final_distance_m'] or 0):.2f} cm  errors {s['errors']}  retried {s['physics_retries']}  "
                      f"{(time.perf_counter() - t0) / 60:.1f} min", flush=True)
    from drake_grasp.visuomotor.report import make_report

    print("\n".join(make_report(args.out)["files"]))


if __name__ == "__main__":
    main()
