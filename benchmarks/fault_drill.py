"""Fault drill: a small real campaign run uninterrupted, then again with a fault mid-run (the leader
killed with SIGKILL, one worker killed with SIGKILL, SIGINT to the leader, SIGTERM to the leader),
each followed by `--resume`; every run's records compared with the uninterrupted run's, trial by
trial (wall times aside): lost, duplicated and differing trials.

    python benchmarks/fault_drill.py --trials 12            # visuomotor single/gpd, 2 workers
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = [sys.executable, "-m", "drake_grasp.cli.app"]
TIMING_KEYS = ("wall_s", "sim_wall_s", "wall_time_s")


def campaign(out: Path, trials: int, resume: bool = False) -> subprocess.Popen:
    argv = CLI + ["experiment", "visuomotor", "--method", "gpd", "--trials", str(trials), "--workers", "2",
                  "--out", str(out)] + (["--resume"] if resume else [])
    # SIGINT as a terminal sends it: a shell's background job inherits it ignored, which Python keeps
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def stored(out: Path) -> list[tuple[str, dict]]:
    db = out / "results.sqlite"
    if not db.exists():
        return []
    rows = sqlite3.connect(db).execute("SELECT key, record FROM trials").fetchall()
    return [(k, {a: b for a, b in json.loads(r).items() if a not in TIMING_KEYS}) for k, r in rows]


def wait_for(out: Path, n: int, timeout: float = 600) -> None:
    t0 = time.time()
    while len(stored(out)) < n:
        if time.time() - t0 > timeout:
            raise TimeoutError(f"{out}: fewer than {n} trials after {timeout} s")
        time.sleep(0.3)


def children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            kids = [int(c) for c in f.read().split()]
    except OSError:
        return []
    return kids + [g for k in kids for g in children(k)]


def compare(reference: dict, out: Path) -> dict:
    rows = stored(out)
    keys = [k for k, _ in rows]
    got = dict(rows)
    return {"stored": len(rows), "lost": len(set(reference) - set(got)), "duplicated": len(keys) - len(set(keys)),
            "differing": sum(1 for k in reference if k in got and got[k] != reference[k])}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=12)
    args = ap.parse_args()
    n, third = args.trials, max(2, args.trials // 3)
    root = Path(tempfile.mkdtemp(prefix="fault_drill_"))
    p = campaign(root / "reference", n)
    p.communicate()
    reference = dict(stored(root / "reference"))
    assert len(reference) == n, f"the uninterrupted run stored {len(reference)} of {n}"

    rows = []
    for name, fault in (("SIGKILL to the leader", "kill_leader"), ("SIGKILL to one worker", "kill_worker"),
                        ("SIGINT to the leader", "sigint"), ("SIGTERM to the leader", "sigterm")):
        out = root / fault
        p = campaign(out, n)
        wait_for(out, third)
        kids = children(p.pid)
        if fault == "kill_leader":
            p.send_signal(signal.SIGKILL)
        elif fault == "kill_worker":
            workers = [k for k in kids if "forkserver" not in open(f"/proc/{k}/cmdline").read()]
            os.kill(workers[-1], signal.SIGKILL)
        else:
            p.send_signal(signal.SIGINT if fault == "sigint" else signal.SIGTERM)
        _, err = p.communicate()
        at_fault = len(stored(out))
        time.sleep(3)  # anything still running after its leader is gone would go on storing / computing
        orphans = [k for k in kids if os.path.exists(f"/proc/{k}") and
                   "State:\tZ" not in open(f"/proc/{k}/status").read()]
        last = (err.strip().splitlines() or [""])[-1]
        if fault != "kill_worker":  # a killed worker's trial is retried by the running campaign itself
            resumed = campaign(out, n, resume=True)
            resumed.communicate()
        c = compare(reference, out)
        rows.append((name, p.returncode, at_fault, len(orphans), last[:110], c))
    print(f"uninterrupted: {n} trials (visuomotor single / gpd, 2 workers); each interrupted run below then resumed with --resume (the killed worker's run went on by itself)\n")
    print("| fault | exit code | trials stored at the fault | processes left after 3 s | last line | "
          "stored after resume | lost | duplicated | differing |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, rc, at, orph, last, c in rows:
        print(f"| {name} | {rc} | {at} | {orph} | {last} | {c['stored']} | {c['lost']} | {c['duplicated']} | "
              f"{c['differing']} |")


if __name__ == "__main__":
    main()
