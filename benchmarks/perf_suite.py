"""Issue 32's benchmark suite: every figure against its baseline measured in this run, interleaved
(A B A B ...), median and p95. Writes benchmarks/results.json and benchmarks/results.md.

    python benchmarks/perf_suite.py [--quick]

Sections: fp32 matmul peak; GR-ConvNet inference (torch eager vs the ONNX runtime graph, 1 and 2
threads, fraction of the peak); a Niryo trial (baseline = the trial code of commit BASELINE, loaded
from git, vs today's), with its profile as shares of wall time; 6-DOF pose generation minus
inference; the first trial's penalty in a fresh process; the GR-ConvNet dataset (labelling old vs
culled, samples/s) with its profile; held-out accuracy (torch vs ONNX) on a small generated folder.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib.util
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
BASELINE = "e5e5d6d"  # the commit before issue 32's changes
REFERENCE = [
    {"what": "seed paper: grasp pose generation, Jetson Nano", "value": "0.46 s / 0.49 s", "kind": "reference"},
    {"what": "GR-ConvNet paper: inference, GPU", "value": "20 ms", "kind": "reference"},
]


def stats(v) -> dict:
    v = np.asarray(v, dtype=float)
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "n": int(v.size)}


def interleaved(fns: dict, reps: int, warm: int = 2) -> dict:
    for f in fns.values():
        for _ in range(warm):
            f()
    ts = {k: [] for k in fns}
    for _ in range(reps):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            ts[k].append((time.perf_counter() - t0) * 1000)
    return {k: stats(v) for k, v in ts.items()}


# ---- matmul peak -----------------------------------------------------------------------------
def matmul_peak(threads: int, n: int = 1024, reps: int = 10) -> float:
    """GFLOP/s of a float32 n x n torch matmul (the best of reps)."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    best = 1e9
    for _ in range(reps + 2):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best / 1e9


def grconvnet_macs(net) -> int:
    macs = []

    def hook(m, inp, out):
        if isinstance(m, torch.nn.ConvTranspose2d):
            macs.append(inp[0].numel() * m.out_channels * m.kernel_size[0] * m.kernel_size[1])
        elif isinstance(m, torch.nn.Conv2d):
            macs.append(out.numel() * m.in_channels * m.kernel_size[0] * m.kernel_size[1])

    hs = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d))]
    with torch.no_grad():
        net(torch.zeros(1, net.config.in_channels, net.config.size, net.config.size))
    for h in hs:
        h.remove()
    return int(sum(macs))


def bench_inference(reps: int) -> dict:
    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS
    from drake_grasp.niryo.grconvnet import load_model
    from drake_grasp.niryo.runtime import InferenceConfig, runtime_model

    net = load_model(DEFAULT_WEIGHTS)
    macs = grconvnet_macs(net)
    x = torch.randn(1, 4, 224, 224)
    out = {"macs": macs}
    for threads in (1, 2):
        peak = matmul_peak(threads)
        torch.set_num_threads(threads)
        fast = runtime_model(net, InferenceConfig(runtime="onnx", threads=threads))

        def eager():
            with torch.no_grad():
                net(x)

        def inference_mode_cl():
            with torch.inference_mode():
                net(x)

        r = interleaved({"torch_eager": eager, "torch_inference_mode": inference_mode_cl, "onnx": lambda: fast(x)}, reps)
        for k, v in r.items():
            v["ratio_vs_eager"] = v["median"] / r["torch_eager"]["median"]
            v["gflops"] = 2 * macs / (v["median"] / 1000) / 1e9
            v["fraction_of_peak"] = v["gflops"] / peak
        out[f"threads_{threads}"] = {"matmul_peak_gflops": peak, **r}
    torch.set_num_threads(1)
    return out


# ---- Niryo trial -----------------------------------------------------------------------------
def _baseline_trial_module():
    """The trial module as it was at BASELINE (the library modules it imports are today's; their
    interfaces are unchanged), for the old-vs-new comparison in one process."""
    src = subprocess.run(["git", "show", f"{BASELINE}:drake_grasp/niryo/trial.py"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "baseline_trial.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("baseline_trial", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["baseline_trial"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _golden_specs():
    from drake_grasp.niryo.trial import TrialSpec

    g = json.loads((ROOT / "tests" / "golden" / "golden_trials.json").read_text())["niryo"]
    return [TrialSpec(**c["spec"]) for c in g]


def bench_trial(reps: int) -> dict:
    from drake_grasp.niryo import trial as new
    from drake_grasp.niryo.runtime import InferenceConfig

    old = _baseline_trial_module()
    torch.set_num_threads(1)  # as the campaign workers
    specs = [s for s in _golden_specs() if s.object != "drill"][:2]  # two full picks
    old.default_model()
    new.default_model(InferenceConfig(runtime="onnx"))
    new.default_model()
    rows = {"baseline": [], "new_torch": [], "new_onnx": []}
    for spec in specs:  # warm both paths once (imports, caches)
        old.run_niryo_trial(spec)
        new.run_niryo_trial(spec)
    for _ in range(reps):
        for spec in specs:
            rows["baseline"].append(old.run_niryo_trial(spec).to_dict())
            rows["new_torch"].append(new.run_niryo_trial(spec).to_dict())
            rows["new_onnx"].append(new.run_niryo_trial(spec, inference=InferenceConfig(runtime="onnx")).to_dict())
    keys = ("success", "completed", "failure", "grasp_rank", "grasp_xyz", "sim_time_s", "lift_height_m", "slip_mm")
    same = all(all(a[k] == b[k] for k in keys) for a, b in zip(rows["baseline"], rows["new_torch"]))
    same_onnx = all(all(a[k] == b[k] for k in keys if k != "slip_mm") for a, b in zip(rows["baseline"], rows["new_onnx"]))
    out = {"specs": [s.key for s in specs], "outcomes_identical_torch": same, "outcomes_identical_onnx_except_slip": same_onnx}
    for k, rs in rows.items():
        wall = [r["wall_time_s"] for r in rs]
        pose = [r["pose_generation_ms"] for r in rs]
        inf = [r["inference_ms"] for r in rs]
        out[k] = {"wall_s": stats(wall), "pose_generation_ms": stats(pose), "inference_ms": stats(inf),
                  "pose_minus_inference_ms": stats(np.subtract(pose, inf))}
    for k in ("new_torch", "new_onnx"):
        for m in ("wall_s", "pose_generation_ms", "pose_minus_inference_ms", "inference_ms"):
            out[k][m]["ratio_vs_baseline"] = out[k][m]["median"] / out["baseline"][m]["median"]
    return out


def trial_profile() -> dict:
    """Shares of one trial's wall time (cProfile, so Python shares are inflated by its overhead)."""
    from drake_grasp.niryo import trial as new

    spec = _golden_specs()[0]
    new.default_model()
    new.run_niryo_trial(spec)
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    new.run_niryo_trial(spec)
    pr.disable()
    wall = time.perf_counter() - t0
    st = pstats.Stats(pr).stats

    def cum(pred):
        return sum(v[3] for (f, _l, n), v in st.items() if pred(f, n))

    def tot(pred):
        return sum(v[2] for (f, _l, n), v in st.items() if pred(f, n))

    advance = cum(lambda f, n: "AdvanceTo" in n)
    py_in_advance = cum(lambda f, n: n in ("_update", "_calc", "_triggered_update", "monitor_fn") or "_calc" in n and "drake_grasp" in f)
    parts = {
        "diagram build + context": cum(lambda f, n: n == "build_niryo_diagram") + cum(lambda f, n: n == "CreateDefaultContext"),
        "rendering (capture + set-up warm frame)": cum(lambda f, n: n == "warm_up_camera") + cum(lambda f, n: n == "_copy_image") + 0.0,
        "depth noise": cum(lambda f, n: n == "apply" and "camera.py" in f),
        "ArUco calibration": cum(lambda f, n: n == "calibrate" and "aruco.py" in f),
        "network": cum(lambda f, n: n == "forward" and "grconvnet.py" in f) + cum(lambda f, n: n == "__call__" and "runtime.py" in f),
        "preprocess + decoding": cum(lambda f, n: n in ("network_input", "decode", "grasp_depths")),
        "IK (grasp selection)": cum(lambda f, n: n == "select_grasp"),
    }
    capture = cum(lambda f, n: n == "_update" and "camera.py" in f)
    parts["rendering (capture + set-up warm frame)"] += max(capture - parts["depth noise"], 0.0)
    perception_in_advance = sum(parts[k] for k in ("depth noise", "ArUco calibration", "network", "preprocess + decoding",
                                                   "IK (grasp selection)")) + capture - parts["depth noise"]
    parts["physics stepping + C++ systems"] = tot(lambda f, n: "AdvanceTo" in n)
    parts["Python systems and monitor (excl. perception)"] = max(advance - parts["physics stepping + C++ systems"]
                                                                 - perception_in_advance, 0.0)
    parts["store"] = 0.0  # in-process trial: the campaign's store write is ~ms per trial
    parts["other"] = max(wall - sum(parts.values()), 0.0)
    return {"wall_s": wall, "shares": {k: v / wall for k, v in parts.items()}, "seconds": parts}


def first_trial_penalty(rounds: int = 2) -> dict:
    """Fresh processes running three trials each (baseline code and today's): first trial's pose
    generation and inference against the median of the later ones."""
    code = r"""
import json, sys, torch
sys.path.insert(0, %r)
from benchmarks.perf_suite import _baseline_trial_module, _golden_specs
torch.set_num_threads(1)
if sys.argv[1] == 'baseline':
    m = _baseline_trial_module(); run = m.run_niryo_trial
else:
    from drake_grasp.niryo import protocol
    protocol._init_worker()  # what a campaign worker does at start
    from drake_grasp.niryo.trial import run_niryo_trial as run
spec = _golden_specs()[0]
print(json.dumps([run(spec).to_dict() for _ in range(3)]))
""" % str(ROOT)
    runs = {"baseline": [], "new": []}
    for _round in range(rounds):  # interleaved fresh processes: baseline, new, baseline, new
        for which in ("baseline", "new"):
            env = {**os.environ, "PYTHONPATH": str(ROOT)}
            p = subprocess.run([sys.executable, "-c", code, which], capture_output=True, text=True, env=env, cwd=ROOT)
            runs[which].append(json.loads(p.stdout.strip().splitlines()[-1]))
    out = {}
    for which, rounds_ in runs.items():
        pg = [[r["pose_generation_ms"] for r in recs] for recs in rounds_]
        inf = [[r["inference_ms"] for r in recs] for recs in rounds_]
        out[which] = {"pose_generation_ms": pg, "inference_ms": inf,
                      "first_over_rest_pose": float(np.median([v[0] / np.median(v[1:]) for v in pg])),
                      "first_over_rest_inference": float(np.median([v[0] / np.median(v[1:]) for v in inf]))}
    return out


# ---- dataset -----------------------------------------------------------------------------------
def bench_dataset(scenes: int) -> dict:
    from drake_grasp.niryo import dataset as D
    from drake_grasp.niryo.rectangles import write_cornell
    import cv2

    D._worker_init()
    r = D._WORKER["renderer"]
    t = {"render": [], "label_old": [], "label_new": [], "write": []}
    same = True
    tmp = Path(tempfile.mkdtemp())
    for i in range(scenes + 2):
        rng, _u, placed, X_WC, _tilt = D._scene(r, 0, i, 0.15)
        for p in placed:
            D._grasps_O(p.key)  # per-worker cache, filled once per object over a dataset
        t0 = time.perf_counter()
        rgb, depth = r.render(placed, X_WC, rng, noise=True)
        t1 = time.perf_counter()
        order = ("old", "new") if i % 2 == 0 else ("new", "old")
        res, dt = {}, {}
        for which in order:
            s0 = time.perf_counter()
            res[which] = D.rectangles_for_scene(placed, D._grasps_O, X_WC, r.camera, depth, np.random.default_rng(i),
                                                culled=which == "new")
            dt[which] = time.perf_counter() - s0
        same &= [x.as_dict() for x in res["old"]] == [x.as_dict() for x in res["new"]]
        w0 = time.perf_counter()
        cv2.imwrite(str(tmp / "r.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(tmp / "d.tiff"), depth.astype(np.float32))
        write_cornell(tmp / "cpos.txt", res["new"])
        w1 = time.perf_counter()
        if i >= 2:
            t["render"].append(t1 - t0)
            t["label_old"].append(dt["old"])
            t["label_new"].append(dt["new"])
            t["write"].append(w1 - w0)
    old = np.add(np.add(t["render"], t["label_old"]), t["write"])
    new = np.add(np.add(t["render"], t["label_new"]), t["write"])
    out = {"scenes": scenes, "labels_identical": bool(same),
           "sample_s_old": stats(old), "sample_s_new": stats(new),
           "samples_per_s_old": float(len(old) / np.sum(old)), "samples_per_s_new": float(len(new) / np.sum(new)),
           "speedup": float(np.sum(old) / np.sum(new)),  # samples/s over the whole set
           "paired_ratio_new_over_old": stats(np.divide(new, old)),
           "shares_old": {k: float(np.sum(t[k]) / np.sum(old)) for k in ("render", "label_old", "write")},
           "shares_new": {k: float(np.sum(t[k]) / np.sum(new)) for k in ("render", "label_new", "write")}}
    return out


def bench_accuracy(scenes: int) -> dict:
    """Image-wise accuracy of the shipped weights, torch vs ONNX, on a freshly generated folder."""
    from drake_grasp.niryo import dataset as D
    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS
    from drake_grasp.niryo.grconvnet import load_model
    from drake_grasp.niryo.runtime import InferenceConfig, runtime_model
    from drake_grasp.niryo.train import evaluate, prepare

    folder = Path(tempfile.mkdtemp()) / "acc"
    D.generate(folder, scenes, seed=2024, workers=1, progress=False)
    samples = [s for s in D.find_samples(folder) if s.meta.get("split", "seen") == "seen"]
    prepared = [prepare(s) for s in samples]
    net = load_model(DEFAULT_WEIGHTS)
    a = evaluate(net, prepared)
    b = evaluate(runtime_model(net, InferenceConfig(runtime="onnx", threads=1)), prepared, net.config)
    return {"scenes": scenes, "seed": 2024, "images": a["images"], "torch_accuracy": a["accuracy"],
            "onnx_accuracy": b["accuracy"], "difference_points": 100 * (b["accuracy"] - a["accuracy"])}


# ---- report ------------------------------------------------------------------------------------
def markdown(res: dict) -> str:
    L = ["# Issue 32 benchmark results", "", f"`make bench` ({res['command']}), {res['when']}, torch {torch.__version__}, "
         f"{os.cpu_count()} cores. Every ratio is against the baseline measured in the same run (interleaved).", ""]
    inf = res["inference"]
    L += ["## GR-ConvNet inference (1x4x224x224)", "", f"{inf['macs'] / 1e9:.2f} GMAC per image.", "",
          "| threads | runtime | median ms | p95 ms | vs torch eager | GFLOP/s | of fp32 matmul peak |", "|---|---|---|---|---|---|---|"]
    for th in (1, 2):
        d = inf[f"threads_{th}"]
        for k in ("torch_eager", "torch_inference_mode", "onnx"):
            v = d[k]
            L.append(f"| {th} | {k} | {v['median']:.1f} | {v['p95']:.1f} | {v['ratio_vs_eager']:.2f}x | {v['gflops']:.0f} | "
                     f"{100 * v['fraction_of_peak']:.0f} % of {d['matmul_peak_gflops']:.0f} |")
    tr = res["trial"]
    L += ["", "## Niryo protocol trial (1 torch thread, as the workers)", "",
          f"Trials {', '.join(tr['specs'])}; outcomes identical to the baseline (torch runtime): "
          f"{tr['outcomes_identical_torch']}; with ONNX (all but slip_mm): {tr['outcomes_identical_onnx_except_slip']}.", "",
          "| path | wall s median | p95 | vs baseline | pose gen ms | pose gen - inference ms | vs baseline | inference ms |",
          "|---|---|---|---|---|---|---|---|"]
    for k in ("baseline", "new_torch", "new_onnx"):
        v = tr[k]
        rw = v["wall_s"].get("ratio_vs_baseline", 1.0)
        rp = v["pose_minus_inference_ms"].get("ratio_vs_baseline", 1.0)
        L.append(f"| {k} | {v['wall_s']['median']:.2f} | {v['wall_s']['p95']:.2f} | {rw:.2f}x | {v['pose_generation_ms']['median']:.0f} | "
                 f"{v['pose_minus_inference_ms']['median']:.0f} | {rp:.2f}x | {v['inference_ms']['median']:.0f} |")
    pr = res["trial_profile"]
    L += ["", f"Profile of one trial (today's code, torch runtime; cProfile, {pr['wall_s']:.2f} s):", "",
          "| part | share of wall time |", "|---|---|"]
    L += [f"| {k} | {100 * v:.1f} % |" for k, v in pr["shares"].items()]
    ft = res["first_trial"]
    L += ["", "## First trial in a fresh process", "", "| path | pose gen ms (3 trials per fresh process) | first / rest (median over processes) | inference first / rest |", "|---|---|---|---|"]
    for k in ("baseline", "new"):
        v = ft[k]
        L.append(f"| {k} | {' / '.join(', '.join(f'{x:.0f}' for x in r) for r in v['pose_generation_ms'])} | {v['first_over_rest_pose']:.2f}x | "
                 f"{v['first_over_rest_inference']:.2f}x |")
    ds = res["dataset"]
    L += ["", "## GR-ConvNet dataset (one process)", "", f"{ds['scenes']} scenes, labels identical: {ds['labels_identical']}.", "",
          "| path | s/sample median | p95 | samples/s | render | labelling | writing |", "|---|---|---|---|---|---|---|"]
    for k, lab in (("old", "label_old"), ("new", "label_new")):
        v, sh = ds[f"sample_s_{k}"], ds[f"shares_{k}"]
        L.append(f"| {k} | {v['median']:.2f} | {v['p95']:.2f} | {ds[f'samples_per_s_{k}']:.2f} | {100 * sh['render']:.0f} % | "
                 f"{100 * sh[lab]:.0f} % | {100 * sh['write']:.0f} % |")
    pr_ = ds["paired_ratio_new_over_old"]
    L += ["", f"Speed-up: {ds['speedup']:.2f}x samples/s over the set (samples/s = scenes / total time; render, label, "
          f"write; grasp sampling is cached per object and left out); per scene new/old {pr_['median']:.2f}x median, "
          f"{pr_['p95']:.2f}x p95."]
    if res.get("accuracy"):
        a = res["accuracy"]
        L += ["", "## Held-out accuracy (image-wise, Cornell metric)", "",
              f"{a['images']} images of a {a['scenes']}-scene folder generated with seed {a['seed']}: torch "
              f"{100 * a['torch_accuracy']:.1f} %, ONNX {100 * a['onnx_accuracy']:.1f} % ({a['difference_points']:+.1f} points)."]
    L += ["", "## Reference rows (not measured here)", "", "| what | value |", "|---|---|"]
    L += [f"| {r['what']} | {r['value']} |" for r in REFERENCE]
    return "\n".join(L) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks"))
    args = ap.parse_args(argv)
    q = args.quick
    res = {"command": "python benchmarks/perf_suite.py" + (" --quick" if q else ""), "when": time.strftime("%Y-%m-%d %H:%M"),
           "baseline_commit": BASELINE, "reference": REFERENCE}
    steps = [("inference", lambda: bench_inference(6 if q else 25)),
             ("trial", lambda: bench_trial(1 if q else 3)),
             ("trial_profile", trial_profile),
             ("first_trial", lambda: first_trial_penalty(1 if q else 2)),
             ("dataset", lambda: bench_dataset(3 if q else 10)),
             ("accuracy", lambda: bench_accuracy(6 if q else 24))]
    for name, fn in steps:
        t0 = time.perf_counter()
        res[name] = fn()
        print(f"{name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    out = Path(args.out)
    (out / "results.json").write_text(json.dumps(res, indent=2))
    (out / "results.md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
