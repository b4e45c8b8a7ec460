"""GR-ConvNet training costs in one run: one optimiser step (batch 8, C = 16 RGB-D, float32) in the
default memory layout against channels-last (what `train grconvnet` uses), and, with --data, the
preparation of one image with the whole-file rectangle path against the line-by-line reader and
per-rectangle transform, plus one augmented example (input and targets) as training draws it.
Ratios are against the first of each pair, measured alternately in the same run.

    python benchmarks/grconvnet_train_step.py [--threads 2] [--steps 4] [--data data/grconvnet_h_fresh]
"""

import argparse
import math
import time

import numpy as np
import torch

from drake_grasp.niryo.grconvnet import GRConvNet, GRConvNetConfig


def step_times(steps: int, seed: int = 0) -> dict:
    cfg = GRConvNetConfig(channels=16, modality="rgbd")
    torch.manual_seed(seed)
    x = torch.randn(8, 4, 224, 224)
    t = [torch.rand(8, 1, 224, 224) for _ in range(4)]
    nets = {}
    for layout in ("contiguous", "channels_last"):
        torch.manual_seed(seed)
        fmt = torch.channels_last if layout == "channels_last" else torch.contiguous_format
        net = GRConvNet(cfg).to(memory_format=fmt).train()
        nets[layout] = (net, torch.optim.Adam(net.parameters(), 1e-4), x.contiguous(memory_format=fmt))
    times = {k: [] for k in nets}
    for i in range(steps + 1):  # the first step of each warms up
        for layout, (net, opt, xx) in nets.items():
            t0 = time.perf_counter()
            loss = net.loss(xx, t)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if i:
                times[layout].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def prepare_times(data, n: int = 40) -> dict:
    from drake_grasp.niryo import train as T
    from drake_grasp.niryo.dataset import find_samples
    from drake_grasp.niryo.preprocess import transform_rect
    from drake_grasp.niryo.rectangles import _read_cornell_lines

    samples = find_samples(data)[:n]

    def per_rectangle(s):  # what prepare did before: line by line, then one rectangle at a time
        rects = _read_cornell_lines(s.pos_path)
        M = np.eye(2, 3)
        return [transform_rect(r, M) for r in rects]

    out = {"images": len(samples), "rectangles_per_image": 0.0}
    t_line = t_fast = 0.0
    for s in samples:
        t0 = time.perf_counter()
        per_rectangle(s)
        t_line += time.perf_counter() - t0
        t0 = time.perf_counter()
        p = T.prepare(s)
        t_fast += time.perf_counter() - t0
        out["rectangles_per_image"] += len(p.rects) / len(samples)
    prepared = [T.prepare(s) for s in samples]
    cfg, rng = GRConvNetConfig(channels=16, modality="rgbd"), np.random.default_rng(0)
    t0 = time.perf_counter()
    for p in prepared:
        T.example(p, cfg, rotation=float(rng.uniform(-math.pi, math.pi)), zoom=float(rng.uniform(0.7, 1.0)))
    out.update(rectangles_line_by_line_ms=1000 * t_line / len(samples), prepare_ms=1000 * t_fast / len(samples),
               example_ms=1000 * (time.perf_counter() - t0) / len(samples))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--data", help="a Cornell-format folder for the preparation timings")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), cpu capability {torch.backends.cpu.get_cpu_capability()}")
    s = step_times(args.steps)
    print(f"step, batch 8, float32: contiguous {s['contiguous']:.2f} s, channels-last {s['channels_last']:.2f} s "
          f"({s['channels_last'] / s['contiguous']:.2f}x)", flush=True)
    if args.data:
        p = prepare_times(args.data)
        print(f"{p['images']} images, {p['rectangles_per_image']:.0f} rectangles each: the rectangles line by line and "
              f"one at a time {p['rectangles_line_by_line_ms']:.0f} ms; the whole prepare now {p['prepare_ms']:.0f} ms "
              f"({p['prepare_ms'] / p['rectangles_line_by_line_ms']:.2f}x of the old rectangle part alone); "
              f"one augmented example {p['example_ms']:.0f} ms")


if __name__ == "__main__":
    main()
