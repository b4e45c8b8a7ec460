"""Memory of a campaign over its trials: the resident memory of the leader and all its workers,
sampled every half second while a visuomotor campaign runs serially (one recycled worker) and
pooled (two), and the growth per trial averaged over the run (the slope of a line fitted to RSS
against trials done, between the first trial and the last). pydrake never frees a diagram that holds a Python LeafSystem
(drake#22515): without recycling a process grows ~10 MB a visuomotor trial.

    python benchmarks/campaign_memory.py --trials 100 --scenario single --method gpd
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time


def tree_rss_mb(pid: int) -> float:
    """RSS of a process and its descendants (MB), from /proc."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) / 1024
            with open(f"/proc/{p}/task/{p}/children") as f:
                todo += [int(c) for c in f.read().split()]
        except OSError:
            pass
    return total


def measure(workers: int, trials: int, scenario: str, method: str) -> dict:
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.visuomotor.trial import run_campaign, visuomotor_specs

    out = tempfile.mkdtemp(prefix=f"mem_w{workers}_")
    samples, stop = [], threading.Event()

    def sample():
        db = os.path.join(out, "results.sqlite")
        while not stop.is_set():
            n = 0
            if os.path.exists(db):
                try:
                    st = ResultsStore(db, readonly=True)
                    n = len(st.done_keys(f"visuomotor/{scenario}/{method}/clean"))
                    st.close()
                except Exception:
                    pass
            samples.append((time.perf_counter(), n, tree_rss_mb(os.getpid())))
            time.sleep(0.5)

    t = threading.Thread(target=sample, daemon=True)
    t.start()
    t0 = time.perf_counter()
    run_campaign(visuomotor_specs(scenario, method, trials, seed=0), out, workers=workers, progress=False)
    wall = time.perf_counter() - t0
    stop.set()
    t.join()
    import numpy as np

    # while trials run (after the first, before the last): RSS against trials done, a line's slope
    run = [s for s in samples if 1 <= s[1] < trials] or samples
    n, rss = np.array([s[1] for s in run], float), np.array([s[2] for s in run])
    slope = float(np.polyfit(n, rss, 1)[0]) if len(set(n)) > 1 else float("nan")
    return {"workers": workers, "trials": trials, "wall_s": wall, "rss_first_trial_mb": run[0][2],
            "rss_last_trial_mb": run[-1][2], "rss_max_mb": float(rss.max()), "growth_mb_per_trial": slope}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--scenario", default="single")
    ap.add_argument("--method", default="gpd")
    args = ap.parse_args()
    print("| run | trials | wall s | RSS after trial 1 (MB) | RSS before the last (MB) | max (MB) | growth per trial (MB) |")
    print("|---|---|---|---|---|---|---|")
    for workers, name in ((1, "serial (one recycled worker)"), (2, "pooled (2 workers)")):
        r = measure(workers, args.trials, args.scenario, args.method)
        print(f"| {name} | {r['trials']} | {r['wall_s']:.0f} | {r['rss_first_trial_mb']:.0f} | {r['rss_last_trial_mb']:.0f} | "
              f"{r['rss_max_mb']:.0f} | {r['growth_mb_per_trial']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
