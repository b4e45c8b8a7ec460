"""Two results stores scene by scene: for every campaign they share, the successes of each over the
trials both ran (the same seed gives the same scenes), and how many scenes the second won and lost
against the first, with the two-sided sign test of that split (p). Row-to-row counts move by a few trials between equivalent variants (any change
to the approach re-rolls a fragile trial), so the won/lost split says more than the two totals.

    python -m drake_grasp.visuomotor.analysis.compare results/visuomotor_holds runs/pair_h
    python -m drake_grasp.visuomotor.analysis.compare results/visuomotor_holds runs/pair_h --methods ctr --failures

--failures: also the second store's failed scenes by object (each object counted once in every
failed scene it is in), with the range of their final distance to the closest true grasp.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from drake_grasp.core.stats import sign_test
from drake_grasp.core.store import ResultsStore


def outcomes(store: ResultsStore, campaign: str) -> dict[int, bool]:
    return {int(r["trial"]): bool(r["success"]) for r in store.records(campaign)
            if not str(r.get("failure", "")).startswith("error")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("first", help="a results folder (its results.sqlite): the reference")
    ap.add_argument("second", help="another results folder")
    ap.add_argument("--methods", nargs="+", default=None, help="only these methods' campaigns")
    ap.add_argument("--failures", action="store_true", help="the second store's failed scenes by object")
    args = ap.parse_args(argv)
    stores = []
    for d in (args.first, args.second):
        db = Path(d) / "results.sqlite"
        if not db.is_file():
            print(f"error: {db}: no results store there", file=sys.stderr)
            return 2
        stores.append(ResultsStore(db))
    a, b = stores
    shared = [c for c in a.campaigns(with_trials=True) if c in set(b.campaigns(with_trials=True))]
    if args.methods:
        shared = [c for c in shared if c.split("/")[2] in args.methods]
    if not shared:
        print(f"error: {args.first} and {args.second} share no campaign", file=sys.stderr)
        return 2
    print(f"{'campaign':42s} {'trials':>6s} {'first':>6s} {'second':>6s} {'won':>4s} {'lost':>4s} {'p':>5s}")
    for c in shared:
        x, y = outcomes(a, c), outcomes(b, c)
        both = sorted(set(x) & set(y))
        won = sum(y[t] and not x[t] for t in both)
        lost = sum(x[t] and not y[t] for t in both)
        print(f"{c:42s} {len(both):6d} {sum(x[t] for t in both):6d} {sum(y[t] for t in both):6d} {won:4d} {lost:4d} "
              f"{sign_test(won, lost):5.2f}")
        if args.failures:
            failed = [r for r in b.records(c) if not r["success"] and not str(r.get("failure", "")).startswith("error")]
            if failed:
                d = [r["final_distance_m"] * 100 for r in failed if r.get("final_distance_m") is not None]
                by = Counter(name for r in failed for name in set(r["objects"]))
                print(f"    {len(failed)} failed, final distance {min(d):.1f}-{max(d):.1f} cm: "
                      + ", ".join(f"{k} {n}" for k, n in by.most_common()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
