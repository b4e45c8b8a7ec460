"""Detectors side by side: every Niryo campaign of a results folder ("niryo" = GR-ConvNet,
"niryo/NAME" = another detector behind niryo.detectors), GSR and CR per object with Wilson 95 %
intervals, on the scenes (object, pose, GDP, trial, seed) they share, and the mean over objects of
the per-object GSR (each object counts once, whatever its number of poses). Written to
tables/detectors.md and tables/detectors.json by `drake-grasp plot`."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

from drake_grasp.core.stats import wilson
from drake_grasp.core.store import ResultsStore


def _label(campaign: str) -> str:
    return "grconvnet" if campaign == "niryo" else campaign.split("/", 1)[1]


def _pct(k, n):
    if not n:
        return "—"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}] ({k}/{n})"


def detector_rows(run_dir, shared_only: bool = True) -> tuple[list[str], dict]:
    """(detector labels, {object: {label: (trials, successes, completions)}})."""
    db = Path(run_dir) / "results.sqlite"
    store = ResultsStore(db, readonly=True)
    try:
        camps = [c for c in store.campaigns() if c == "niryo" or c.startswith("niryo/")]
        recs = {c: {r["key"]: r for r in store.records(c)} for c in camps}
    finally:
        store.close()
    if len(camps) < 2:
        return [c for c in map(_label, camps)], {}
    keys = set.intersection(*(set(v) for v in recs.values())) if shared_only else None
    table = defaultdict(dict)
    for c in camps:
        per = defaultdict(lambda: [0, 0, 0])
        for k, r in recs[c].items():
            if keys is not None and k not in keys:
                continue
            t = per[r["object"]]
            t[0] += 1
            t[1] += bool(r["success"])
            t[2] += bool(r["completed"])
        for obj, t in per.items():
            table[obj][_label(c)] = tuple(t)
    return [_label(c) for c in camps], dict(table)


def per_object_mean_gsr(table: dict, label: str) -> float | None:
    """The mean over objects of each object's GSR (%) for one detector of `detector_rows`' table."""
    rates = [s / n for n, s, _ in (row[label] for row in table.values() if label in row) if n]
    return 100 * sum(rates) / len(rates) if rates else None


def detector_table(run_dir) -> dict | None:
    """Writes tables/detectors.md (None when the folder holds one detector's campaign)."""
    labels, table = detector_rows(run_dir)
    if not table:
        return None
    md = ["# Grasp detectors side by side (the same scenes and seeds)", "",
          "GSR = successful grasps / trials, CR = completed / successful; Wilson 95 % intervals.", "",
          "| object | " + " | ".join(f"{d} GSR | {d} CR" for d in labels) + " |",
          "|---|" + "---|---|" * len(labels)]
    totals = {d: [0, 0, 0] for d in labels}
    for obj in sorted(table):
        cells = []
        for d in labels:
            n, s, c = table[obj].get(d, (0, 0, 0))
            totals[d] = [a + b for a, b in zip(totals[d], (n, s, c))]
            cells += [_pct(s, n), _pct(c, s)]
        md.append(f"| {obj} | " + " | ".join(cells) + " |")
    md.append("| **all** | " + " | ".join(f"{_pct(t[1], t[0])} | {_pct(t[2], t[1])}" for t in totals.values()) + " |")
    means = {d: per_object_mean_gsr(table, d) for d in labels}
    cells = ("— | —" if m is None else f"{m:.1f} % | —" for m in means.values())
    md.append("| **per-object mean** | " + " | ".join(cells) + " |")
    out = Path(run_dir) / "tables"
    out.mkdir(exist_ok=True)
    (out / "detectors.md").write_text("\n".join(md) + "\n")
    data = {"detectors": labels, "objects": {o: {d: dict(zip(("trials", "successes", "completions"), v))
                                                 for d, v in row.items()} for o, row in table.items()},
            "per_object_mean_gsr": means, "table": str(out / "detectors.md")}
    (out / "detectors.json").write_text(json.dumps(data, indent=1))
    return data
