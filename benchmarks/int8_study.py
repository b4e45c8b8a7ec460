"""Issue 32's int8 candidate for GR-ConvNet: ONNX Runtime static quantisation (QDQ, int8 weights per
output channel, uint8 activations calibrated on generated scenes) of the runtime's all-convolution
graph, against the float32 graph and torch eager, in one run.

    python benchmarks/int8_study.py --calibration data/grconvnet_s5 --test data/grconvnet_test2 --images 200

Measures, on one and two threads, the median latency (interleaved), and on the first --images
seen-split test images with ground truth: the image-wise Cornell accuracy of each model, and how
often the int8 model's top-1 grasp is the torch model's (same pixel within 1 px and angle within
5 degrees; and the looser "Cornell-same": the int8 grasp would count as correct against the torch
one). Writes benchmarks/int8_results.json. The result decides nothing at run time: the shipped
runtime stays float32 (docs/studies/int8_quantisation.md says why).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VARIANTS = {  # name -> nodes kept in float32
    "int8_all": [],
    "int8_middle": ["/c1/Conv", "/conv/Conv", "/head/Conv"],  # first conv, d5 and the fused head stay fp32
}


def quantise(fp32: Path, out: Path, inputs: list, exclude: list) -> float:
    from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType, quantize_static

    class Reader(CalibrationDataReader):
        def __init__(self):
            self._it = iter(inputs)

        def get_next(self):
            x = next(self._it, None)
            return None if x is None else {"x": x}

    t0 = time.perf_counter()
    quantize_static(str(fp32), str(out), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=exclude)
    return time.perf_counter() - t0


def seen_samples(folder, n: int):
    from drake_grasp.niryo import dataset as D

    return [s for s in D.find_samples(folder) if s.meta.get("split", "seen") == "seen"][:n]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calibration", required=True, help="a Cornell-format folder of training scenes (calibration inputs)")
    ap.add_argument("--test", required=True, help="a held-out Cornell-format folder (another seed)")
    ap.add_argument("--calibration-images", type=int, default=64)
    ap.add_argument("--images", type=int, default=200, help="test images scored")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "int8_results.json"))
    a = ap.parse_args(argv)
    for flag, folder in (("--calibration", a.calibration), ("--test", a.test)):
        if not Path(folder).is_dir():
            print(f"int8_study: {flag} {folder}: no such folder", file=sys.stderr)
            return 2
    import onnxruntime

    from drake_grasp.niryo.detector import DEFAULT_WEIGHTS
    from drake_grasp.niryo.grconvnet import load_model
    from drake_grasp.niryo.preprocess import decode
    from drake_grasp.niryo.rectangles import cornell_correct
    from drake_grasp.niryo.runtime import onnx_bytes, onnx_session as session
    from drake_grasp.niryo.train import example, prepare

    torch.set_num_threads(1)
    net = load_model(DEFAULT_WEIGHTS).eval()
    tmp = Path(tempfile.mkdtemp())
    fp32 = tmp / "fp32.onnx"
    fp32.write_bytes(onnx_bytes(net))
    cal = [example(prepare(s), net.config)[0][None].astype(np.float32)
           for s in seen_samples(a.calibration, a.calibration_images)]
    quant_s = {k: quantise(fp32, tmp / f"{k}.onnx", cal, ex) for k, ex in VARIANTS.items()}
    paths = {"onnx_fp32": fp32, **{k: tmp / f"{k}.onnx" for k in VARIANTS}}

    # latency, interleaved, torch eager as the baseline
    x = np.random.default_rng(0).random((1, net.config.in_channels, net.config.size, net.config.size), dtype=np.float32)
    latency = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        sess = {k: session(str(p), threads) for k, p in paths.items()}
        fns = {"torch_eager": lambda: net(torch.from_numpy(x)),
               **{k: (lambda s=s: s.run(None, {"x": x})) for k, s in sess.items()}}
        times = {k: [] for k in fns}
        with torch.no_grad():
            for f in fns.values():
                f(), f()
            for _ in range(a.reps):
                for k, f in fns.items():
                    t0 = time.perf_counter()
                    f()
                    times[k].append((time.perf_counter() - t0) * 1000)
        base = float(np.median(times["torch_eager"]))
        latency[threads] = {k: {"median_ms": float(np.median(v)), "p95_ms": float(np.percentile(v, 95)),
                                "vs_torch_eager": float(np.median(v)) / base} for k, v in times.items()}
    torch.set_num_threads(1)

    # accuracy and top-1 agreement
    sess = {k: session(str(p), 1) for k, p in paths.items()}
    correct = {k: 0 for k in ["torch", *sess]}
    same = {k: 0 for k in sess}
    cornell_same = {k: 0 for k in sess}
    max_dq = {k: 0.0 for k in sess}
    images = 0
    for s in seen_samples(a.test, a.images):
        xi, _, rects = example(prepare(s), net.config)
        if not rects:
            continue
        images += 1
        with torch.no_grad():
            ref = tuple(t.numpy() for t in net(torch.from_numpy(xi)[None]))
        top_ref, _ = decode(ref, net.config, n=1)
        correct["torch"] += bool(top_ref) and cornell_correct(top_ref[0], rects)
        for k, se in sess.items():
            (maps,) = se.run(None, {"x": xi[None].astype(np.float32)})
            out = tuple(maps[:, i:i + 1] for i in range(4))
            max_dq[k] = max(max_dq[k], float(np.abs(out[0] - ref[0]).max()))
            top, _ = decode(out, net.config, n=1)
            correct[k] += bool(top) and cornell_correct(top[0], rects)
            if top_ref and top:
                r, t = top_ref[0], top[0]
                dang = abs(math.degrees(math.remainder(r.angle - t.angle, math.pi)))
                same[k] += abs(r.x - t.x) <= 1 and abs(r.y - t.y) <= 1 and dang < 5
                cornell_same[k] += cornell_correct(t, [r])
            elif not top_ref and not top:
                same[k] += 1
                cornell_same[k] += 1
    pct = lambda v: 100.0 * v / images if images else None  # noqa: E731
    res = {
        "date": time.strftime("%Y-%m-%d %H:%M"), "onnxruntime": onnxruntime.__version__, "torch": torch.__version__,
        "calibration": {"folder": a.calibration, "images": len(cal)}, "test": {"folder": a.test, "images": images},
        "quantisation_s": quant_s, "float32_nodes": VARIANTS, "latency": latency,
        "accuracy_pct": {k: pct(v) for k, v in correct.items()},
        "accuracy_drop_points": {k: pct(correct["torch"]) - pct(v) for k, v in correct.items() if k != "torch"},
        "top1_identical_pct": {k: pct(v) for k, v in same.items()},
        "top1_cornell_same_pct": {k: pct(v) for k, v in cornell_same.items()},
        "max_abs_q_difference": max_dq,
    }
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
