"""Where GR-ConvNet's top-1 grasp misses under the exact Cornell metric: for each image of a
folder's held-out split (or every image, --all), whether the top-1 rectangle matches, whether any of
the top 5 does, and for a miss what is wrong with it, judged against the ground truth closest to it:

- position: no ground-truth rectangle has its centre within 10 px of the prediction's;
- angle: one does, but none of those is within the metric's 30 degrees;
- overlap: one is within 10 px and 30 degrees, and its IoU is at most 0.25 (width, jaw);
- no peak: no local maximum of the ranking score above the decoder's threshold.

Counts by object (a scene's first object, scale dropped). It measures, decides nothing.

    python benchmarks/grconvnet_failures.py --data data/grconvnet_h [--weights W] [--all] [--views 4] [--ranking R] [--json F]

--views 4 / 8: the maps averaged over quarter turns (and mirror images) of the input first (an
inference-time experiment, dihedral_outputs); --rotation-check N: the sign rules it assumes,
checked on the network's own maps of N images.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter, defaultdict

import numpy as np
import torch

from drake_grasp.core.paths import DEFAULT_GRCONVNET
from drake_grasp.core.training import progress_line
from drake_grasp.niryo.grconvnet import load_model
from drake_grasp.niryo.preprocess import decode
from drake_grasp.niryo.rectangles import ANGLE_THRESHOLD, DEFAULT_RANKING, RANKINGS, angle_difference, cornell_correct
from drake_grasp.niryo.train import evaluation_sets, example, prepare

NEAR_PX = 10.0


def classify(pred, rects) -> tuple[str, float | None]:
    """Why a missed top-1 rectangle misses (module docstring), and for an angle miss the smallest
    angle (degrees) between it and the ground truth within NEAR_PX of it."""
    near = [g for g in rects if math.hypot(g.x - pred.x, g.y - pred.y) <= NEAR_PX]
    if not near:
        return "position", None
    aligned = [g for g in near if angle_difference(pred.angle, g.angle) <= ANGLE_THRESHOLD]
    if aligned:
        return "overlap", None
    return "angle", math.degrees(min(angle_difference(pred.angle, g.angle) for g in near))


def dihedral_outputs(model, x: np.ndarray, views: int, angle_from_input: bool = False):
    """The network's four maps averaged over `views` (1, 4 or 8) rotations by 90 degrees (and,
    at 8, their mirror images) of the input (C, s, s), each mapped back: quality and width as
    they are, the angle as its (cos 2θ, sin 2θ), which a quarter turn negates and a mirror
    image's sin negates. angle_from_input: the angle maps of the input alone (only quality and width
    averaged). An inference-time experiment, not the library's decoder."""
    transforms = [(k, False) for k in range(4 if views >= 4 else 1)] + ([(k, True) for k in range(4)] if views == 8 else [])
    acc = None
    for k, flip in transforms:
        xi = np.rot90(x, k, axes=(1, 2))
        if flip:
            xi = xi[:, :, ::-1]
        q, c, s_, w = [o.numpy()[0, 0] for o in model(torch.from_numpy(np.ascontiguousarray(xi))[None])]
        if flip:
            q, c, s_, w = q[:, ::-1], c[:, ::-1], -s_[:, ::-1], w[:, ::-1]
        sign = -1.0 if k % 2 else 1.0
        maps = [np.rot90(m, -k) for m in (q, sign * c, sign * s_, w)]
        acc = maps if acc is None else [a + m for a, m in zip(acc, maps)]
    maps = [np.ascontiguousarray(a / len(transforms))[None, None] for a in acc]
    if angle_from_input:  # the angle (cos, sin) of the input as it is; quality and width averaged
        maps[1:3] = [o.numpy() for o in model(torch.from_numpy(x)[None])[1:3]]
    return maps


def rotation_check(model, samples, images: int) -> list[dict]:
    """What dihedral_outputs assumes, on the network itself: for each of the first `images`
    samples, the correlation over the pixels where quality > 0.3 between the input's cos 2θ and
    sin 2θ maps and those of the input turned a quarter (turned back), and of its mirror image
    (mirrored back). A quarter turn should negate both (negative correlations), a mirror image sin
    only."""
    rows = []
    with torch.no_grad():
        for s in samples[:images]:
            x, _, _ = example(prepare(s), model.config)

            def maps(xi):
                return [o.numpy()[0, 0] for o in model(torch.from_numpy(np.ascontiguousarray(xi))[None])]

            q, c, s_, _ = maps(x)
            _, cr, sr, _ = maps(np.rot90(x, 1, axes=(1, 2)))
            _, cf, sf, _ = maps(x[:, :, ::-1])
            m = q > 0.3
            corr = lambda a, b: round(float(np.corrcoef(a[m], b[m])[0, 1]), 2)  # noqa: E731
            rows.append({"image": s.name, "pixels": int(m.sum()),
                         "quarter_turn": {"cos": corr(c, np.rot90(cr, -1)), "sin": corr(s_, np.rot90(sr, -1))},
                         "mirror": {"cos": corr(c, cf[:, ::-1]), "sin": corr(s_, sf[:, ::-1])}})
    return rows


def analyse(model, samples, label: str, views: int = 1, angle_from_input: bool = False,
            ranking: str = DEFAULT_RANKING) -> dict:
    model.eval()
    top1 = top5 = n = 0
    kinds: Counter = Counter()
    by_object: dict = defaultdict(lambda: [0, 0])  # object -> [images, top-1 misses]
    distances, angle_off = [], []
    with torch.no_grad():
        for k, s in enumerate(samples, 1):
            p = prepare(s)
            x, _, rects = example(p, model.config)
            if not rects:
                continue
            outputs = model(torch.from_numpy(x)[None]) if views == 1 else dihedral_outputs(model, x, views, angle_from_input)
            preds, _ = decode(outputs, model.config, n=5, ranking=ranking)
            n += 1
            obj = (s.meta.get("objects") or ["?"])[0].split("@")[0]
            by_object[obj][0] += 1
            ok1 = bool(preds) and cornell_correct(preds[0], rects)
            top1 += ok1
            top5 += any(cornell_correct(r, rects) for r in preds)
            if not ok1:
                by_object[obj][1] += 1
                if not preds:
                    kinds["no peak"] += 1
                else:
                    kind, off = classify(preds[0], rects)
                    kinds[kind] += 1
                    if off is not None:
                        angle_off.append(off)
                    distances.append(min(math.hypot(g.x - preds[0].x, g.y - preds[0].y) for g in rects))
            progress_line(label, k, len(samples))
    return {"images": n, "top1": top1, "top5": top5, "misses": dict(kinds),
            "miss_centre_distance_px_median": float(np.median(distances)) if distances else None,
            "angle_miss_degrees": sorted(round(a, 1) for a in angle_off),
            "by_object": {o: {"images": v[0], "misses": v[1]} for o, v in sorted(by_object.items(), key=lambda kv: -kv[1][1])}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--weights", default=str(DEFAULT_GRCONVNET))
    ap.add_argument("--all", action="store_true", help="every image (a test folder), not the held-out split")
    ap.add_argument("--seed", type=int, default=0, help="the split's seed (eval grconvnet's default)")
    ap.add_argument("--val-fraction", type=float, default=0.1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--views", type=int, choices=(1, 4, 8), default=1,
                    help="average the maps over this many quarter turns (8: and mirror images) of the input")
    ap.add_argument("--angle-from-input", action="store_true",
                    help="with --views: average quality and width only, the angle from the input as it is")
    ap.add_argument("--ranking", choices=RANKINGS, default=DEFAULT_RANKING,
                    help=f"the decoder's peak ranking (niryo.rectangles.RANKINGS; default {DEFAULT_RANKING}; "
                         "before 2026-12-25 the library ranked by quality, and --coherence was this flag's "
                         "quality_x_angle_certainty)")
    ap.add_argument("--rotation-check", type=int, metavar="N",
                    help="only print rotation_check on the first N image-wise test images")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = load_model(args.weights)
    seen, unseen = evaluation_sets(args.data, all_test=args.all, seed=args.seed, val_fraction=args.val_fraction)
    if args.rotation_check:
        for row in rotation_check(model, seen, args.rotation_check):
            print(json.dumps(row))
        return 0
    out = {"weights": args.weights, "data": args.data, "all": args.all, "views": args.views,
           "angle_from_input": args.angle_from_input,
           "ranking": args.ranking,
           "image_wise": analyse(model, seen, "image-wise", args.views, args.angle_from_input, args.ranking),
           "object_wise": analyse(model, unseen, "object-wise", args.views, args.angle_from_input, args.ranking)}
    for split in ("image_wise", "object_wise"):
        r = out[split]
        if r["images"]:
            print(f"{split}: top-1 {r['top1']}/{r['images']} ({100 * r['top1'] / r['images']:.1f} %), top-5 "
                  f"{r['top5']} ({100 * r['top5'] / r['images']:.1f} %); misses {r['misses']}, median centre distance "
                  f"to the closest truth {r['miss_centre_distance_px_median']} px; angle misses off by {r['angle_miss_degrees']} deg; most missed: "
                  + ", ".join(f"{o} {v['misses']}/{v['images']}" for o, v in list(r["by_object"].items())[:6]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
