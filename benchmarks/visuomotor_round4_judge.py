"""DAgger round 4's pre-declared rule (docs/studies/dagger.md, "Round 4"), applied to the rows
benchmarks/visuomotor_round4.sh wrote: the pair models/costtogo_holds.pt + runs/vm4/costtogo_m2h3.pt
becomes the default if, over the six CTR rows (400 trials each, seed 0), it succeeds more often
than the default pair's store (results/visuomotor_holds) and no row is lower by more than 4 trials.
Futility stop: once the first three rows (clutter with noise, clutter, clutter-moving with noise)
are run, a total there below the default pair's ends the round. Prints every row run so far beside
the default pair's, scene by scene (won / lost, exact sign test), the issue's target (388 a row),
each row's failures (kinds, their median final distance, the share of trials within 1 cm of a
true grasp) and the verdict; --json writes them as one object.

    python benchmarks/visuomotor_round4_judge.py [--json runs/vm4/judgement.json]
    python benchmarks/visuomotor_round4_judge.py --futility   # exit 3 once the round has failed

Exit status with --futility: 0 go on, 3 the futility stop applies (the script stops there).
"""

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from drake_grasp.core.stats import sign_test
from drake_grasp.core.store import ResultsStore

ROWS = ["clutter/ctr/noise", "clutter/ctr/clean", "clutter-moving/ctr/noise",
        "clutter-moving/ctr/clean", "single/ctr/noise", "single/ctr/clean"]  # the declared order
TRIALS = 400
TARGET = 388  # issue 33: 97 % of 400
MAX_ROW_DROP = 4


def stored_rows(db: Path) -> dict[str, list[dict]]:
    """Every stored CTR row's trial records (error records are not outcomes)."""
    if not db.exists():
        return {}
    store = ResultsStore(db, readonly=True)
    stored = set(store.campaigns(with_trials=True))
    out = {row: [r for r in store.records(f"visuomotor/{row}") if not str(r.get("failure", "")).startswith("error")]
           for row in ROWS if f"visuomotor/{row}" in stored}
    store.close()
    return out


def outcomes(rows: dict[str, list[dict]]) -> dict[str, dict[int, bool]]:
    return {row: {int(r["trial"]): bool(r["success"]) for r in records} for row, records in rows.items()}


def failures(records: list[dict]) -> dict:
    """A row's failures by kind, their median final distance to the closest true grasp, and the
    share of all its trials that ended within 1 cm of one."""
    failed = [r for r in records if not r["success"]]
    dist = [r["final_distance_m"] for r in failed if r.get("final_distance_m") is not None]
    every = [r["final_distance_m"] for r in records if r.get("final_distance_m") is not None]
    return {"kinds": dict(Counter(r.get("failure") for r in failed)),
            "median_final_distance_m": float(np.median(dist)) if dist else None,
            "within_1cm": float(np.mean(np.asarray(every) < 0.01)) if every else None}


def judge(new: dict, ref: dict) -> dict:
    rows = []  # "default": the default pair's successes on the trials the new pair has run
    for row in ROWS:
        x, y = ref.get(row, {}), new.get(row, {})
        done = len(y) == TRIALS and set(y) == set(x)
        both = sorted(set(x) & set(y))
        won = sum(y[t] and not x[t] for t in both)
        lost = sum(x[t] and not y[t] for t in both)
        rows.append({"row": row, "trials": len(y), "complete": done, "default": sum(x[t] for t in both),
                     "new": sum(y.values()), "won": won, "lost": lost, "p": round(sign_test(won, lost), 3),
                     "target_met": done and sum(y.values()) >= TARGET})
    first3 = rows[:3]
    futile = all(r["complete"] for r in first3) and sum(r["new"] for r in first3) < sum(r["default"] for r in first3)
    complete = all(r["complete"] for r in rows)
    total_new, total_ref = sum(r["new"] for r in rows), sum(r["default"] for r in rows)
    passes = complete and total_new > total_ref and all(r["default"] - r["new"] <= MAX_ROW_DROP for r in rows)
    if futile:
        verdict = "round 4 failed (futility stop): the default pair stays"
    elif not complete:
        verdict = "undecided: rows still to run"
    else:
        verdict = "the new pair becomes the default" if passes else "round 4 failed: the default pair stays"
    return {"rows": rows, "futile": futile, "complete": complete, "total_new": total_new,
            "total_default": total_ref, "rule_passes": passes, "verdict": verdict}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default="runs/visuomotor_m2h3/results.sqlite")
    ap.add_argument("--default-store", default="results/visuomotor_holds/results.sqlite")
    ap.add_argument("--futility", action="store_true", help="exit 3 if the futility stop applies")
    ap.add_argument("--json", help="write the figures and the verdict here")
    args = ap.parse_args(argv)
    ref_rows, new_rows = stored_rows(Path(args.default_store)), stored_rows(Path(args.store))
    if len(ref_rows) != len(ROWS):
        print(f"error: {args.default_store}: lacks some of the six CTR rows", file=sys.stderr)
        return 2
    j = judge(outcomes(new_rows), outcomes(ref_rows))
    for r in j["rows"]:
        if r["trials"]:
            r["failures_default"], r["failures_new"] = failures(ref_rows[r["row"]]), failures(new_rows[r["row"]])
    print("| row (CTR) | trials | default pair | with m2h3 | won / lost (p) | >= 388 |")
    print("|---|---|---|---|---|---|")
    for r in j["rows"]:
        if r["trials"]:
            print(f"| {r['row']} | {r['trials']} | {r['default']} | {r['new']} | {r['won']} / {r['lost']} "
                  f"({r['p']:.2f}) | {'yes' if r['target_met'] else 'no'} |")
    print("\n| row | failures (default / m2h3) | their median final distance | trials within 1 cm |")
    print("|---|---|---|---|")
    cm = lambda v: "n/a" if v is None else f"{100 * v:.2f} cm"  # noqa: E731
    pct = lambda v: "n/a" if v is None else f"{100 * v:.1f} %"  # noqa: E731
    for r in j["rows"]:
        if r["trials"]:
            a, b = r["failures_default"], r["failures_new"]
            print(f"| {r['row']} | {a['kinds']} / {b['kinds']} | {cm(a['median_final_distance_m'])} / "
                  f"{cm(b['median_final_distance_m'])} | {pct(a['within_1cm'])} / {pct(b['within_1cm'])} |")
    print(f"\ntotal {j['total_new']} against {j['total_default']} over the rows run; verdict: {j['verdict']}")
    if args.json:
        Path(args.json).write_text(json.dumps(j, indent=2) + "\n")
    return 3 if args.futility and j["futile"] else 0


if __name__ == "__main__":
    sys.exit(main())
