"""A worker of benchmarks/visuomotor_bench.py: runs, in the drake_grasp its PYTHONPATH names (the
baseline tree or this one), the commands it reads one JSON line at a time on stdin, and answers
each with one JSON line on stdout. Only the API both trees share is used (run_visuomotor_trial,
visuomotor_specs, dataset._init and dataset._chunk), so the same worker times the old and the new
code. Trials run with one torch thread, as the campaign workers do."""

import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

OUT = os.fdopen(os.dup(sys.stdout.fileno()), "w")
sys.stdout = sys.stderr  # anything the library prints stays off the answers


def main():
    import numpy as np
    import torch

    torch.set_num_threads(1)
    import drake_grasp
    from drake_grasp.visuomotor import dataset as D
    from drake_grasp.visuomotor import trial as E

    tmp = tempfile.mkdtemp(prefix="vm_bench_")
    for line in sys.stdin:
        cmd = json.loads(line)
        op = cmd["op"]
        if op == "hello":
            ans = {"package": str(Path(drake_grasp.__file__).parent)}
        elif op == "trial":
            spec = E.visuomotor_specs(cmd["scenario"], cmd["method"], cmd["trial"] + 1, seed=cmd.get("seed", 0),
                                      motion_noise=cmd.get("motion_noise", False))[cmd["trial"]]
            if spec.method in E.NETWORK_METHODS:
                E.default_model()  # once per process, as in a campaign worker: not the trial's time
            t0 = time.perf_counter()
            rec = E.run_visuomotor_trial(spec).to_dict()
            wall = time.perf_counter() - t0
            ans = {"wall_s": wall, "record": {k: v for k, v in rec.items() if k not in ("wall_s", "sim_wall_s")}}
        elif op == "dataset_init":
            t0 = time.perf_counter()
            D._init()
            from drake_grasp.visuomotor.cost import object_grasps

            for model in D._W["renderer"].pool.values():  # a long generation's steady state
                object_grasps(model)
            ans = {"wall_s": time.perf_counter() - t0}
        elif op == "chunk":
            t0 = time.perf_counter()
            _, n = D._chunk((tmp, cmd["chunk"], cmd["seed"]))
            wall = time.perf_counter() - t0
            z = np.load(Path(tmp) / f"chunk_{cmd['chunk']:05d}.npz")
            digests = {k: hashlib.sha256(np.ascontiguousarray(z[k]).tobytes()).hexdigest() for k in sorted(z.files)}
            ans = {"wall_s": wall, "images": n, "digests": digests}
        else:
            ans = {"error": f"unknown op {op!r}"}
        OUT.write(json.dumps(ans) + "\n")
        OUT.flush()


if __name__ == "__main__":
    main()
