"""Issue 32's visuomotor figures: the old code against the new, measured in the same run.

    python benchmarks/visuomotor_bench.py [--clutter 5] [--single 3] [--chunks 3] [--no-profile]

The old path is the baseline commit's own code (default 047eb5f, the branch point before the issue
32 changes), extracted with `git archive` into a temporary folder (its models/ a link to this
tree's): nothing in the library keeps a second, slower path alive for the comparison, and the
baseline is exactly what ran before. Two persistent worker processes, one per tree
(benchmarks/visuomotor_bench_worker.py), take the same work in turn, A B A B ...: each clutter
trial, each single trial, each dataset chunk is run by the old code, then by the new, so that the
machine's load (shared with other jobs) falls alike on both. Each figure: the median and p95 of
each side, and new/old as the ratio of the medians. Every pair is also checked for identical
results: the trial records (all fields but the wall times) and the chunk arrays (SHA-256).

Trials: clutter / ctr / motion noise, trials 0.. of the canonical seed (the default network pair),
a worker's first trial (VTK, torch, caches) not counted. Dataset: whole chunks (8 scenes, 128
images) in one process, i.e. images/s per core, after every pool model's antipodal grasps are
cached (a long generation's steady state), a first chunk not counted.

Writes benchmarks/visuomotor_results.json and prints a Markdown table; with the profile (default),
also the shares of profile_visuomotor.py run in each tree.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BASELINE = "047eb5f"  # the branch point of issue 32's visuomotor work
PYTHON = sys.executable


def git(*args) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, check=True, capture_output=True, text=True).stdout.strip()


def baseline_tree(rev: str) -> Path:
    """The baseline commit's drake_grasp and sdf/ in a temporary folder (made once per commit)."""
    sha = git("rev-parse", rev)
    tree = Path(tempfile.gettempdir()) / f"drake_grasp_baseline_{sha[:12]}"
    if not (tree / "drake_grasp").is_dir():
        tmp = Path(tempfile.mkdtemp(prefix="drake_grasp_baseline_"))
        archive = subprocess.run(["git", "archive", sha, "drake_grasp", "sdf"], cwd=ROOT, check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        (tmp / "models").symlink_to(ROOT / "models")
        try:
            tmp.rename(tree)
        except OSError:  # made meanwhile by another run
            pass
    return tree


class Worker:
    def __init__(self, name: str, pythonpath: Path, script: str = "visuomotor_bench_worker.py"):
        self.name = name
        env = {**os.environ, "PYTHONPATH": str(pythonpath)}
        self.proc = subprocess.Popen([PYTHON, str(ROOT / "benchmarks" / script)], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     text=True, cwd=ROOT)

    def __call__(self, **cmd) -> dict:
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the {self.name} worker ended (run it by hand to see why)")
        return json.loads(line)

    def close(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def stats(xs) -> dict:
    xs = [float(x) for x in xs]
    return {"median": float(np.median(xs)), "p95": float(np.percentile(xs, 95)), "n": len(xs), "samples": xs}


def figure(name: str, unit: str, old: list, new: list, identical: bool, better: str, target: float | None) -> dict:
    o, n = stats(old), stats(new)
    ratio = n["median"] / o["median"]
    paired = float(np.median(np.asarray(new, float) / np.asarray(old, float)))  # the same work, run back to back
    met = None
    if target is not None:
        met = bool(identical and (ratio <= target if better == "lower" else ratio >= target))
    return {"figure": name, "unit": unit, "old": o, "new": n, "ratio_new_over_old": ratio,
            "paired_ratio_median": paired, "better": better,
            "target_ratio": target, "identical_results": identical, "target_met": met}


def run_profile(pythonpath: Path, args: list[str]) -> dict | None:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = f.name
    r = subprocess.run([PYTHON, str(ROOT / "benchmarks" / "profile_visuomotor.py"), *args, "--json", out],
                       env={**os.environ, "PYTHONPATH": str(pythonpath)}, cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        print(r.stderr[-2000:], file=sys.stderr)
        return None
    return json.loads(Path(out).read_text())


def markdown(result: dict) -> str:
    lines = ["| figure | old median | old p95 | new median | new p95 | new / old (medians) | new / old (pairs' median) "
             "| target | identical results | met |",
             "|---|---:|---:|---:|---:|---:|---:|---:|:---:|:---:|"]
    for f in result["figures"]:
        t = "" if f["target_ratio"] is None else ("<= " if f["better"] == "lower" else ">= ") + f"{f['target_ratio']:g}x"
        met = "" if f["target_met"] is None else ("yes" if f["target_met"] else "no")
        lines.append(f"| {f['figure']} ({f['unit']}, n={f['new']['n']}) | {f['old']['median']:.2f} | {f['old']['p95']:.2f} | "
                     f"{f['new']['median']:.2f} | {f['new']['p95']:.2f} | {f['ratio_new_over_old']:.2f}x | "
                     f"{f['paired_ratio_median']:.2f}x | {t} | "
                     f"{'yes' if f['identical_results'] else 'NO'} | {met} |")
    return "\n".join(lines)


def profile_markdown(result: dict) -> str:
    out = []
    for kind, prof in result.get("profiles", {}).items():
        if not prof.get("old") or not prof.get("new"):
            continue
        unit = "trial" if kind != "dataset" else "image"
        old = {r["part"]: r["share"] for r in prof["old"]["rows"]}
        new = {r["part"]: r for r in prof["new"]["rows"]}
        wo = prof["old"][f"wall_s_per_{unit}"]
        wn = prof["new"][f"wall_s_per_{unit}"]
        out.append(f"\n{kind}: shares of each tree's own wall time per {unit} (old {wo:.3f} s, new {wn:.3f} s; "
                   "profiled apart, not interleaved: compare shares)\n")
        out.append(f"| part | old share | new share | new s per {unit} |")
        out.append("|---|---:|---:|---:|")
        for part in sorted(set(old) | set(new), key=lambda p: -old.get(p, 0.0)):
            r = new.get(part)
            share = "" if r is None else f"{100 * r['share']:.1f} %"
            secs = "" if r is None else f"{r['seconds_per_' + unit]:.4f}"
            out.append(f"| {part} | {100 * old.get(part, 0.0):.1f} % | {share} | {secs} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default=BASELINE, help="the old code's commit (default %(default)s)")
    ap.add_argument("--clutter", type=int, default=5, help="clutter trials per side")
    ap.add_argument("--single", type=int, default=3, help="single-object trials per side")
    ap.add_argument("--chunks", type=int, default=3, help="dataset chunks (128 images) per side")
    ap.add_argument("--no-profile", action="store_true", help="skip the per-tree profiles")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "visuomotor_results.json"))
    args = ap.parse_args(argv)

    t_start = time.perf_counter()
    old_tree = baseline_tree(args.baseline)
    load0 = os.getloadavg()
    A, B = Worker("old", old_tree), Worker("new", ROOT)
    packages = {"old": A(op="hello")["package"], "new": B(op="hello")["package"]}
    print(f"old: {packages['old']} ({args.baseline})\nnew: {packages['new']}", file=sys.stderr)
    figures = []
    try:
        for w in (A, B):  # warm-up, not counted: VTK, torch, the network weights
            w(op="trial", scenario="single", method="ctr", trial=0, seed=99)
        trials = {}
        for scenario, n, noise in (("clutter", args.clutter, True), ("single", args.single, False)):
            old, new, same = [], [], True
            for t in range(n):
                cmd = dict(op="trial", scenario=scenario, method="ctr", trial=t, seed=0, motion_noise=noise)
                a, b = A(**cmd), B(**cmd)
                old.append(a["wall_s"])
                new.append(b["wall_s"])
                same &= a["record"] == b["record"]
                print(f"{scenario} trial {t}: old {a['wall_s']:.2f} s, new {b['wall_s']:.2f} s, "
                      f"{'identical' if a['record'] == b['record'] else 'RECORDS DIFFER'}", file=sys.stderr)
            trials[scenario] = (old, new, same)
        figures.append(figure("clutter trial wall time (ctr, motion noise)", "s", *trials["clutter"], "lower", 0.5))
        figures.append(figure("single trial wall time (ctr)", "s", *trials["single"], "lower", None))
        for w in (A, B):
            w(op="dataset_init")
            w(op="chunk", chunk=1000, seed=0)  # warm-up chunk, not counted
        old, new, same = [], [], True
        for c in range(args.chunks):
            a, b = A(op="chunk", chunk=c, seed=0), B(op="chunk", chunk=c, seed=0)
            old.append(a["images"] / a["wall_s"])
            new.append(b["images"] / b["wall_s"])
            same &= a["digests"] == b["digests"]
            print(f"dataset chunk {c}: old {old[-1]:.0f}, new {new[-1]:.0f} images/s, "
                  f"{'identical' if a['digests'] == b['digests'] else 'ARRAYS DIFFER'}", file=sys.stderr)
        figures.append(figure("visuomotor dataset, one core", "images/s", old, new, same, "higher", 2.0))
    finally:
        A.close()
        B.close()
    profiles = {}
    if not args.no_profile:
        for kind, pargs in (("clutter", ["--scenario", "clutter", "--trials", "2"]), ("dataset", ["--dataset", "--chunks", "1"])):
            profiles[kind] = {"old": run_profile(old_tree, pargs), "new": run_profile(ROOT, pargs)}
    head = git("rev-parse", "--short", "HEAD")
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    result = {
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "command": "python benchmarks/visuomotor_bench.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "baseline": git("rev-parse", "--short", args.baseline), "new": head + ("+dirty" if dirty else ""),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "loadavg_start": load0,
                    "loadavg_end": os.getloadavg(),
                    "caveat": "a shared machine: other jobs ran beside this one; ratios of interleaved runs, "
                              "not absolute seconds, are the figures"},
        "figures": figures, "profiles": profiles, "wall_s": time.perf_counter() - t_start,
    }
    Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    print(f"\nvisuomotor, {result['date']}, old {result['baseline']} vs new {result['new']}, "
          f"load average {load0[0]:.1f} -> {result['machine']['loadavg_end'][0]:.1f} on {os.cpu_count()} CPUs\n")
    print(markdown(result))
    print(profile_markdown(result))
    return result


if __name__ == "__main__":
    main()
