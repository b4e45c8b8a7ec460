"""`drake-grasp holds build visuomotor | grconvnet`: the hold tables behind ground truth that holds
(core.holds).

Every antipodal grasp a downward gripper can close on, of every object of a dataset's pool in each
of its orientations, executed once in the gripper-only physics scene and labelled by whether it
held: the visuomotor labels' grasp sets (400 surface samples, where the trial's grasp motion closes)
or GR-ConvNet's (niryo.holds: 3000 samples, where the Niryo pick's vertical approach closes; grasps
within 2 mm and 5 degrees of a tested one take its label instead of running: niryo.holds.grconvnet_test). The
tables are cached files in --out (one per object x approach, named by what decides them), so a
rerun builds only what is missing; an interrupted build keeps every finished table, and each
unfinished table's executed grasps beside it (FILE.npz.partial), which the rerun does not run again.
`dataset visuomotor --holds DIR` and `dataset grconvnet --holds DIR` then label with the grasps
that held.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from drake_grasp.cli.common import (_emit, add_executor_args, checked_workers, count, executor_choice,
                                    output_folder)


def _pool(names):
    """The visuomotor dataset's pool (catalogue at three scales, procedural shapes, held-out shapes),
    or of it the keys of the given names (a catalogue name: all its scales); a name outside the pool
    is a library entry or mesh file, as `dataset visuomotor --objects` takes them."""
    from drake_grasp.core.scene import CATALOGUE_SCALES, given_pool, object_pools

    seen, unseen = object_pools(CATALOGUE_SCALES)
    pool = {**seen, **unseen}
    if not names:
        return pool
    out, extra = {}, []
    for n in names:
        hit = {k: m for k, m in pool.items() if k == n or k.split("@")[0] == n}
        if hit:
            out.update(hit)
        else:
            extra.append(n)
    if extra:
        from drake_grasp.cli.objects import resolve_objects

        out.update(given_pool(resolve_objects(extra, "--objects")))
    return out


# surface samples of each system's grasp sets (visuomotor.cost.object_grasps' default, and
# niryo.holds.GT_SURFACE_SAMPLES: a test checks both)
SAMPLES = {"visuomotor": 400, "grconvnet": 3000}


def _items(kind: str, pool: dict, height: str, workers: int = 1, ex: dict | None = None) -> list:
    if kind == "grconvnet":  # 3,000 samples an object: minutes for a large pool, so shared out and shown
        from drake_grasp.niryo.holds import hold_table_items

        def shown(done, total):
            sys.stderr.write(f"\rholds build: where the pick closes, {done}/{total} objects   ")
            sys.stderr.flush()

        items = hold_table_items(pool, workers, progress=shown, **(ex or {}))
        sys.stderr.write("\n")
        return items
    from drake_grasp.visuomotor.holdtruth import hold_table_items

    return hold_table_items(pool, height=height)


def cmd_build(args) -> int:
    from drake_grasp.core.holds import HoldTest, build_tables, candidates, executions, table_summaries
    from drake_grasp.core.store import Interrupted

    ex = executor_choice(args)
    args.workers = checked_workers(args.workers, args=args)
    pool = _pool(args.objects)
    out = output_folder(args.out)
    if args.kind == "grconvnet":
        from drake_grasp.niryo.holds import grconvnet_test

        test = grconvnet_test()
    else:
        test = HoldTest()
    height = getattr(args, "height", "executed")
    t_items = time.perf_counter()
    items = _items(args.kind, pool, height, args.workers, ex)
    n = sum(len(candidates(g, d)) for _, _, g, d in items)
    share = ""
    if test.shares:
        runs = 0
        for _, _, g, d in items:
            idx = candidates(g, d)
            runs += len(executions(g.center[idx], g.axis[idx], test)[1])
        share = (f" executed as {runs} (a grasp within {1000 * test.share_radius_m:g} mm and "
                 f"{test.share_angle_deg:g} degrees of a tested one takes its label)")
    print(f"holds build {args.kind}: {len(pool)} objects, {len(items)} tables, {n} grasps{share}, found in "
          f"{time.perf_counter() - t_items:.0f} s; those not yet in {out} are run, about 0.5-1.3 s of one core each",
          flush=True)
    t0 = time.perf_counter()

    def progress(done, total):
        rate = done / max(time.perf_counter() - t0, 1e-9)
        sys.stderr.write(f"\rholds build: {done}/{total} grasps, {rate:.1f}/s, eta {(total - done) / max(rate, 1e-9):.0f} s   ")
        sys.stderr.flush()

    tables = [(m, g, d) for _, m, g, d in items]
    try:
        summaries = build_tables(tables, out, test, args.workers, progress=progress, **ex)
    except Interrupted:  # the index lists every table there, then the command line says what is kept
        _write_index(out, test, items, table_summaries(tables, out, test), args.kind, height)
        raise
    sys.stderr.write("\n")
    index = _write_index(out, test, items, summaries, args.kind, height)
    built = sum(s["built"] for s in summaries)
    cand = sum(s["candidates"] for s in summaries)
    held = sum(s["held"] for s in summaries)
    print(f"{built} tables built, {len(summaries) - built} already there, in {time.perf_counter() - t0:.0f} s; "
          f"{held} of {cand} candidate grasps held ({100 * held / max(cand, 1):.1f} %), "
          f"{sum(s['unsolved'] for s in summaries)} unsolvable (diverged at both time steps: not held); index {index}")
    if args.table:
        by = {}
        for s in summaries:
            c, h = by.get(s["key"], (0, 0))
            by[s["key"]] = (c + s["candidates"], h + s["held"])
        print("| object | candidates | held | share |\n|---|---|---|---|")
        for k, (c, h) in by.items():
            print(f"| {k} | {c} | {h} | {100 * h / max(c, 1):.1f} % |")
    _emit(args, {"out": str(out), "tables": len(summaries), "built": built, "candidates": cand, "held": held,
                 "wall_s": time.perf_counter() - t0})
    return 0


def _write_index(out: Path, test, items, summaries, system: str, height: str) -> Path:
    """DIR/tables.json: the test's motions, and what each table there holds (the system whose grasp
    sets it tests, their surface samples, its key, height, file, candidates, held, unsolved; where its
    grasps shared executions, tested and how near shares), merged with the entries already listed;
    a table not (yet) built is not listed."""
    for (key, _, _, _), s in zip(items, summaries):
        s.update(system=system, n_samples=SAMPLES[system], key=key, height=height)
        if test.shares:  # which of its grasps ran is in the table (`tested`); how near shares, here
            s.update(share_radius_m=test.share_radius_m, share_angle_deg=test.share_angle_deg)
    index = out / "tables.json"
    old = json.loads(index.read_text()) if index.exists() else {}
    known = {}
    for t in old.get("tables", []):  # entries written before the system was named: the visuomotor ones
        t.setdefault("system", "visuomotor")
        t.setdefault("n_samples", old.get("n_samples", SAMPLES["visuomotor"]))
        known[(t["key"], t["file"])] = t
    known.update({(s["key"], s["file"]): {k: v for k, v in s.items() if k not in ("built", "exists")}
                  for s in summaries if s["exists"] and s["candidates"]})
    motions = {k: v for k, v in test.as_config().items() if not k.startswith("share_")}  # as every system's tables
    index.write_text(json.dumps({"test": motions, "tables": list(known.values())}, indent=1) + "\n")
    return index


def add_commands(sub) -> None:
    h = sub.add_parser("holds", help="hold tables: every ground-truth grasp executed in a gripper-only physics "
                       "scene, labelled by whether it held", description=__doc__.split("\n\n")[0])
    ops = h.add_subparsers(dest="op", required=True, metavar="OP")
    b = ops.add_parser("build", help="build the missing hold tables of a dataset's objects (cached, resumable)")
    kinds = b.add_subparsers(dest="kind", required=True, metavar="SYSTEM")
    v = kinds.add_parser("visuomotor", help="the tables `dataset visuomotor --holds DIR` reads")
    g = kinds.add_parser("grconvnet", help="the tables over GR-ConvNet's grasp sets (3000 surface samples per "
                         "object), each grasp tested where the Niryo pick's vertical approach closes on it (near-duplicates "
                         "within 2 mm and 5 degrees share one execution)")
    for p in (v, g):
        p.add_argument("--out", required=True, help="the tables' folder (files holds_*.npz and tables.json)")
        p.add_argument("--objects", nargs="+", default=None, metavar="OBJECT",
                       help="only these (a catalogue name: all three scales; a procedural shape; or a library entry "
                       "or mesh file); default the whole pool: catalogue, procedural and held-out shapes")
    v.add_argument("--height", choices=("executed", "centre"), default="executed",
                   help="where the jaws close: where the trial's fixed grasp motion closes at the grasp's (x, y, yaw), "
                   "2 cm below the highest surface under the TCP (default: what dataset visuomotor --holds reads), "
                   "or at the grasp's centre")
    for p in (v, g):
        p.add_argument("--workers", type=count, default=2)
        p.add_argument("--table", action="store_true", help="print the share held per object")
        add_executor_args(p)
        p.add_argument("--json", action="store_true")
        p.set_defaults(func=cmd_build)
