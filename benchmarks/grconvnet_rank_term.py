"""How large the "ranked" quality target's term (niryo.grconvnet.peak_ranking_loss) is beside the
quality map's smooth-L1 term, for given weights on training images of a folder: the basis of its
weight (RANK_WEIGHT) in docs/studies/grconvnet_training.md, round 12. Measures, decides nothing.

    python benchmarks/grconvnet_rank_term.py --data data/grconvnet_h --weights W [--images 48] [--augmented]

Images: `--images` drawn (seed 0) from the folder's training split (seed 0, 10 % validation), as
niryo.train.example makes them; --augmented: each with the trainer's random rotation and 0.7-1.0
zoom (seed 0), as training sees them. Float32, no autocast. Prints the term's mean, median and share
above 1 at the shipped temperature (and at 0.02 and 0.1), and the quality smooth-L1's mean.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np
import torch
import torch.nn.functional as F

from drake_grasp.niryo.grconvnet import RANK_TEMPERATURE, load_model, peak_ranking_loss
from drake_grasp.niryo.train import example, grconvnet_sets, prepare

TEMPERATURES = (0.02, RANK_TEMPERATURE, 0.1)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--weights", required=True)
    ap.add_argument("--images", type=int, default=48)
    ap.add_argument("--augmented", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    model = load_model(args.weights).eval()
    train, _, _ = grconvnet_sets(args.data, 0, 0.1)
    rng = np.random.default_rng(0)
    chosen = rng.choice(len(train), args.images, replace=False)
    terms, l1 = [], []
    with torch.no_grad():
        for i in chosen:
            kw = ({"rotation": float(rng.uniform(-math.pi, math.pi)), "zoom": float(rng.uniform(0.7, 1.0))}
                  if args.augmented else {})
            x, t, _ = example(prepare(train[i]), model.config, **kw)
            q, c, s, _ = model(torch.from_numpy(x)[None])
            tq, tc, ts, _ = [torch.from_numpy(t)[None, k : k + 1] for k in range(4)]
            terms.append([peak_ranking_loss(q, tq, tc, ts, c, s, temperature=T).item() for T in TEMPERATURES])
            l1.append(F.smooth_l1_loss(q, tq).item())
    g = np.array(terms)
    out = {"weights": args.weights, "images": args.images, "augmented": args.augmented,
           "term": {str(T): {"mean": round(float(g[:, k].mean()), 4), "median": round(float(np.median(g[:, k])), 4),
                             "share_above_1": round(float((g[:, k] > 1).mean()), 4)} for k, T in enumerate(TEMPERATURES)},
           "quality_smooth_l1_mean": round(float(np.mean(l1)), 4)}
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
    sys.exit(0)
