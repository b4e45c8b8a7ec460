"""Round 9's pre-declared rule (docs/studies/grconvnet_training.md, "Round 9"), applied to what
benchmarks/grconvnet_round9.sh wrote: (a) on test4 under the exact metric round 9's image-wise and
object-wise accuracies are both at least round 5's; (b) the Niryo protocol with round 9 meets
issue 33's targets (perpendicular mean GSR >= 99 %, mean CR >= 97 %; lateral mean GSR >= 95 %,
mean CR >= 93 %; marker_not_found 0) with no more than 3 fewer successes than results/niryo.
Prints both rounds' test4 figures (both metrics), the protocol's table beside the canonical
store's, the failures and the verdict; --json writes them as one object.

    python benchmarks/grconvnet_round9_judge.py [--json runs/grc9/judgement.json]
"""

import argparse
import json
from pathlib import Path

from drake_grasp.core.store import ResultsStore
from drake_grasp.niryo.report import summaries_of

TARGETS = {"perpendicular": (99.0, 97.0), "lateral": (95.0, 93.0)}  # (mean GSR, mean CR), percent


def last_json(path: Path) -> dict:
    lines = [x for x in path.read_text().splitlines() if x.startswith("{")]
    if not lines:
        raise SystemExit(f"{path}: no --json summary line (has the step finished?)")
    return json.loads(lines[-1])


def protocol(db: Path) -> dict:
    if not db.exists():
        raise SystemExit(f"{db}: no results database (has the protocol run?)")
    store = ResultsStore(db, readonly=True)
    records = store.records("niryo") if "niryo" in store.campaigns() else store.records()
    store.close()
    s = summaries_of(records)
    return {"trials": len(records), "successes": s["all"]["successes"], "failures": s["all"]["failures"],
            **{k: {"mean_gsr": s[k]["mean_gsr"], "mean_cr": s[k]["mean_cr"], "trials": s[k]["trials"]}
               for k in TARGETS if k in s}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="runs/grc9")
    ap.add_argument("--protocol", default="runs/niryo_round9/results.sqlite")
    ap.add_argument("--canonical", default="results/niryo/results.sqlite")
    ap.add_argument("--json", help="write the figures and the verdict here")
    args = ap.parse_args(argv)
    runs = Path(args.runs)
    ev = {r: last_json(runs / f"eval_round{r}_test4.log") for r in (5, 9)}
    print("| round | image-wise exact | object-wise exact | image-wise reference | object-wise reference | images (seen / unseen) |")
    print("|---|---|---|---|---|---|")
    for r, e in ev.items():
        ref = e.get("reference", {})
        print(f"| {r} | {100 * e['image_wise_accuracy']:.1f} % | {100 * e['object_wise_accuracy']:.1f} % | "
              f"{100 * ref['image_wise_accuracy']:.1f} % | {100 * ref['object_wise_accuracy']:.1f} % | "
              f"{e['images']} / {e['object_wise_images']} |")
    a = all(ev[9][k] >= ev[5][k] for k in ("image_wise_accuracy", "object_wise_accuracy"))
    p9, p0 = protocol(Path(args.protocol)), protocol(Path(args.canonical))
    print("\n| GDP set | round 9 GSR / CR | canonical GSR / CR | target |\n|---|---|---|---|")
    met = []
    for k, (g, c) in TARGETS.items():
        ok = p9[k]["mean_gsr"] >= g and p9[k]["mean_cr"] >= c
        met.append(ok)
        print(f"| {k} | {p9[k]['mean_gsr']:.1f} / {p9[k]['mean_cr']:.1f} % | {p0[k]['mean_gsr']:.1f} / "
              f"{p0[k]['mean_cr']:.1f} % | >= {g:g} / {c:g} % {'met' if ok else 'missed'} |")
    mnf = p9["failures"].get("marker_not_found", 0)
    fewer = p0["successes"] - p9["successes"]
    b = all(met) and mnf == 0 and fewer <= 3 and p9["trials"] == p0["trials"]
    print(f"\nround 9: {p9['successes']} of {p9['trials']} successes, canonical {p0['successes']} of {p0['trials']}; "
          f"failures {p9['failures'] or 'none'}; marker_not_found {mnf}")
    verdict = "ship round 9" if a and b else "round 5 stays"
    print(f"(a) test4 exact >= round 5 on both splits: {a}; (b) protocol targets and <= 3 fewer successes: {b}; "
          f"verdict: {verdict}")
    if args.json:
        Path(args.json).write_text(json.dumps({"eval": ev, "protocol_round9": p9, "protocol_canonical": p0,
                                               "rule_a": a, "rule_b": b, "verdict": verdict}, indent=2))


if __name__ == "__main__":
    main()
