"""Ray against the local pool, on this machine, in one run (issue 30's figures; docs/cluster.md).

    python benchmarks/ray_throughput.py [--trials 40] [--scenario clutter] [--method ctr]
                                        [--no-cluster] [--out benchmarks/ray_results.json]

1. The driver's cost per record: ResultsStore.add (one SQLite commit) with the rollback journal
   (the store before the campaign's write-ahead log) and in the campaign's WAL mode, on an idle disk
   and with a background writer fsyncing a file in a loop (a busy disk), median and p95 of 300; and
   the driver's whole CPU time per record over a 400-trial campaign of trials that take no CPU
   (local pool and Ray).
2. Ray's start-up (ray.init with 2 CPUs, in a fresh process) and the per-task overhead of a trivial
   item on Ray and on the local pool.
3. A visuomotor campaign (default 40 clutter CTR trials, seed 0), each run a fresh
   `drake-grasp experiment visuomotor` process: the local pool (--workers 2) and a local Ray
   instance (--executor ray, 2 CPUs) in --rounds interleaved rounds; with --nice15 one more Ray run
   at Ray's default worker niceness; and a two-node Ray cluster on localhost (`ray start --head
   --num-cpus 1` and a second `ray start --address ... --num-cpus 1`; skipped with --no-cluster).
   For each: the command's wall time, the trials per minute over the trials' own finish times
   (start-up excluded), the trials' own mean wall time, and whether the records equal the local
   pool's (wall times aside).
Machines of this kind differ by up to ~2x: only the ratios within one run compare.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from drake_grasp.core.store import ResultsStore  # noqa: E402

TIMING = ("wall_s", "sim_wall_s", "wall_time_s")


def _stats(xs) -> dict:
    xs = np.asarray(xs) * 1000.0
    return {"median_ms": round(float(np.median(xs)), 3), "p95_ms": round(float(np.percentile(xs, 95)), 3)}


def _disk_load(folder: str, stop):
    """A busy disk: 256 KB written and fsynced in a loop until `stop` is set."""
    block = os.urandom(1 << 18)
    with open(Path(folder) / "load.bin", "wb") as f:
        while not stop.is_set():
            f.write(block)
            f.flush()
            os.fsync(f.fileno())
            if f.tell() > (64 << 20):
                f.seek(0)


def per_record(folder: Path, n: int = 300) -> dict:
    spec = {"scenario": "clutter", "method": "ctr", "trial": 0, "seed": 123456789, "iterations": 75}
    record = {**spec, "key": "k", "success": True, "completed": True, "failure": None,
              "final_distance_m": 0.01234, "iterations_used": 31, "wall_s": 9.6}
    out = {}
    for load in (False, True):
        stop = mp.Event()
        loader = None
        if load:
            loader = mp.Process(target=_disk_load, args=(str(folder), stop), daemon=True)
            loader.start()
            time.sleep(1.0)
        for mode in ("rollback", "wal"):
            db = folder / f"{mode}_{int(load)}.sqlite"
            st = ResultsStore(db)
            times = []

            def run():
                for i in range(n):
                    t = time.perf_counter()
                    st.add("c", f"k{i:05d}", spec, {**record, "key": f"k{i:05d}"})
                    times.append(time.perf_counter() - t)

            if mode == "wal":
                with st.write_ahead():
                    run()
            else:
                run()
            st.close()
            out[f"{mode}, {'busy' if load else 'idle'} disk"] = _stats(times)
        if loader is not None:
            stop.set()
            loader.join(5)
    return out


def _trivial(x):
    return x


def overheads(tasks: int = 200) -> dict:
    code = ("import time; t = time.perf_counter(); from drake_grasp.core import executor_ray as E; "
            "E.connect(workers=2); print(time.perf_counter() - t)")
    t = time.perf_counter()
    start = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                 cwd=ROOT).stdout.strip().splitlines()[-1])
    proc_wall = time.perf_counter() - t
    from drake_grasp.core.executor import LocalPoolExecutor
    from drake_grasp.core.executor_ray import RayExecutor, connect, ray

    res = {"ray_init_s": round(start, 2), "ray_init_process_wall_s": round(proc_wall, 2)}
    connect(workers=2)
    for name, ex in (("local pool", LocalPoolExecutor(2, tasks_per_worker=None)), ("ray", RayExecutor(2))):
        for rnd in ("first", "warm"):  # first: new worker processes start and import (on Ray: torch too)
            t = time.perf_counter()
            assert sorted(ex.map_unordered(_trivial, range(tasks))) == list(range(tasks))
            res[f"per_task_ms, {name}, {rnd}"] = round((time.perf_counter() - t) / tasks * 1000, 3)
        ex.close()
    ray.shutdown()
    return res


@dataclasses.dataclass(frozen=True)
class _Spec:
    trial: int

    @property
    def key(self) -> str:
        return f"t{self.trial:05d}"


def _quick_trial(spec):
    time.sleep(0.01)  # a trial that takes no CPU: the driver's own cost is what is left
    return {"trial": spec.trial}, {"key": spec.key, "trial": spec.trial, "success": True, "failure": None,
                                   "final_distance_m": 0.01 * spec.trial, "objects": ["cube"] * 5}


def driver_per_record(folder: Path, n: int = 400) -> dict:
    """The driver's CPU time per record (time.process_time of this process over a campaign of n
    trials that take no CPU, through run_stored_campaign: dispatch, wait, result, SQLite commit,
    progress line), on the local pool and on Ray."""
    from drake_grasp.core.executor_ray import connect, ray
    from drake_grasp.core.store import run_stored_campaign

    specs = [_Spec(t) for t in range(n)]
    out = {}
    connect(workers=2)
    for name, executor in (("local pool", "local"), ("ray", "ray")):
        t, w = time.process_time(), time.perf_counter()
        recs = run_stored_campaign(folder / name.replace(" ", "_"), "c", {}, specs, _quick_trial, workers=2,
                                   progress=True, executor=executor)
        cpu, wall = time.process_time() - t, time.perf_counter() - w
        assert len(recs) == n
        out[name] = {"driver_cpu_ms_per_record": round(cpu / n * 1000, 3), "wall_ms_per_record": round(wall / n * 1000, 3)}
    ray.shutdown()
    return out


def _records(folder: Path) -> list[dict]:
    con = sqlite3.connect(f"file:{folder / 'results.sqlite'}?mode=ro", uri=True)
    rows = [json.loads(r[0]) for r in con.execute("SELECT record FROM trials ORDER BY key")]
    return [{k: v for k, v in r.items() if k not in TIMING and not k.endswith("_ms")} for r in rows]


def _trial_walls(folder: Path) -> dict:
    """The trials' own wall times (record wall_s): what a trial costs inside its worker."""
    con = sqlite3.connect(f"file:{folder / 'results.sqlite'}?mode=ro", uri=True)
    w = [json.loads(r[0]).get("wall_s") for r in con.execute("SELECT record FROM trials")]
    w = [x for x in w if x is not None]
    return {"trial_wall_mean_s": round(float(np.mean(w)), 3), "trial_wall_sum_s": round(float(np.sum(w)), 1)} if w else {}


def _throughput(folder: Path) -> float:
    con = sqlite3.connect(f"file:{folder / 'results.sqlite'}?mode=ro", uri=True)
    t = sorted(r[0] for r in con.execute("SELECT finished_at FROM trials"))
    return (len(t) - 1) / (t[-1] - t[0]) * 60.0 if len(t) > 1 else float("nan")


def campaign(folder: Path, args, extra=(), env=None) -> dict:
    cmd = [str(Path(sys.executable).parent / "drake-grasp"), "experiment", "visuomotor", "--scenario", args.scenario,
           "--method", args.method, "--trials", str(args.trials), "--workers", "2", "--out", str(folder), *extra]
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()[-2000:]}")
    return {"command": " ".join(cmd[1:]), "wall_s": round(wall, 1), "trials_per_min": round(_throughput(folder), 2),
            **_trial_walls(folder)}


def cluster(tmp: Path, args) -> dict | None:
    ray_bin = str(Path(sys.executable).parent / "ray")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_worker_niceness": "0"}  # as docs/cluster.md starts nodes
    port = 6391
    t = time.perf_counter()
    head = subprocess.run([ray_bin, "start", "--head", "--num-cpus", "1", "--port", str(port),
                           "--include-dashboard", "false", "--disable-usage-stats"], capture_output=True, text=True,
                          env=env)
    if head.returncode != 0:
        print(f"ray start --head failed: {head.stderr[-500:]}", file=sys.stderr)
        return None
    t_head = time.perf_counter() - t
    try:
        t = time.perf_counter()
        node = subprocess.run([ray_bin, "start", "--address", f"127.0.0.1:{port}", "--num-cpus", "1",
                               "--disable-usage-stats"], capture_output=True, text=True, env=env)
        if node.returncode != 0:
            print(f"ray start (second node) failed: {node.stderr[-500:]}", file=sys.stderr)
            return None
        t_node = time.perf_counter() - t
        res = campaign(tmp / "two_nodes", args, ("--executor", "ray", "--address", f"127.0.0.1:{port}"), env)
        res.update(head_start_s=round(t_head, 1), node_start_s=round(t_node, 1))
        return res
    finally:
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, text=True, env=env)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--scenario", default="clutter")
    ap.add_argument("--method", default="ctr")
    ap.add_argument("--no-cluster", action="store_true", help="skip the two-node localhost cluster")
    ap.add_argument("--skip-campaigns", action="store_true", help="only the per-record and per-task figures")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved local / Ray rounds")
    ap.add_argument("--nice15", action="store_true", help="also a round with Ray's default worker niceness (15)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "ray_results.json"))
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="ray_bench_"))
    result = {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(),
              "load_before": os.getloadavg()[0]}
    try:
        print("driver cost per record ...", file=sys.stderr, flush=True)
        result["per_record"] = per_record(tmp)
        print(json.dumps(result["per_record"], indent=1), file=sys.stderr, flush=True)
        print("the driver's CPU time per record ...", file=sys.stderr, flush=True)
        result["driver_per_record"] = driver_per_record(tmp)
        print(json.dumps(result["driver_per_record"], indent=1), file=sys.stderr, flush=True)
        print("Ray start-up and per-task overhead ...", file=sys.stderr, flush=True)
        result["overheads"] = overheads()
        print(json.dumps(result["overheads"], indent=1), file=sys.stderr, flush=True)
        if not args.skip_campaigns:
            runs, folders = {}, {}
            variants = [("local pool", (), None), ("ray, one node", ("--executor", "ray"), None)]
            for rnd in range(args.rounds):  # interleaved: a drift of the machine hits both alike
                for name, extra, env in variants:
                    folder = tmp / f"{name.replace(', ', '_').replace(' ', '_')}_{rnd}"
                    print(f"round {rnd + 1}: {args.trials} {args.scenario}/{args.method} trials, {name} ...",
                          file=sys.stderr, flush=True)
                    runs.setdefault(name, []).append(campaign(folder, args, extra, env))
                    folders.setdefault(name, []).append(folder)
            if args.nice15:  # Ray's default worker niceness, for the record of why it is changed
                name = "ray, one node, worker niceness 15 (Ray's default)"
                print(f"{args.trials} trials, {name} ...", file=sys.stderr, flush=True)
                folder = tmp / "ray_nice15"
                runs[name] = [campaign(folder, args, ("--executor", "ray"), {**os.environ, "RAY_worker_niceness": "15"})]
                folders[name] = [folder]
            if not args.no_cluster:
                print("two-node localhost Ray cluster (1 CPU each) ...", file=sys.stderr, flush=True)
                two = cluster(tmp, args)
                if two is not None:
                    runs["ray, two nodes"] = [two]
                    folders["ray, two nodes"] = [tmp / "two_nodes"]
            base = _records(folders["local pool"][0])
            local_rate = float(np.sum([r["trials_per_min"] for r in runs["local pool"]]))
            summary = {}
            for name, rs in runs.items():
                rate = float(np.sum([r["trials_per_min"] for r in rs]))
                summary[name] = {
                    "rounds": rs,
                    "records_equal_local": all(_records(f) == base for f in folders[name]),
                    "mean_trials_per_min": round(rate / len(rs), 2),
                    "ratio_vs_local": round(rate / len(rs) / (local_rate / len(runs["local pool"])), 3),
                }
            result["campaigns"] = summary
            result["successes"] = sum(bool(r.get("success")) for r in base)
        result["load_after"] = os.getloadavg()[0]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
