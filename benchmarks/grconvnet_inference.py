"""GR-ConvNet inference time per 224x224 image, C = 32 against C = 16, RGB-D and depth-only, in one
run (ratios against C = 32 RGB-D measured here, so the comparison does not depend on the day).

    python benchmarks/grconvnet_inference.py [--threads 2] [--reps 30]
"""

import argparse
import time

import numpy as np
import torch

from drake_grasp.niryo.grconvnet import GRConvNet, GRConvNetConfig, count_parameters


def time_model(net, n_in, reps):
    x = torch.randn(1, n_in, 224, 224)
    with torch.no_grad():
        for _ in range(3):
            net(x)
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            net(x)
            ts.append((time.perf_counter() - t0) * 1000)
    return float(np.median(ts)), float(np.percentile(ts, 95))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=30)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), batch 1, 224x224")
    print(f"{'model':<18}{'params':>10}{'median ms':>11}{'p95 ms':>9}{'vs C32':>8}")
    base = None
    for c in (32, 16):
        for modality in ("rgbd", "depth"):
            cfg = GRConvNetConfig(channels=c, modality=modality)
            net = GRConvNet(cfg).eval()
            med, p95 = time_model(net, cfg.in_channels, args.reps)
            base = base or med
            print(f"C={c} {modality:<13}{count_parameters(net):>10,}{med:>11.1f}{p95:>9.1f}{med / base:>8.2f}", flush=True)


if __name__ == "__main__":
    main()
