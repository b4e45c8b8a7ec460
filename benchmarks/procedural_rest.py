"""Do the procedural shapes stay in the orientations datasets place them in?

core.scene.place_objects puts a procedural shape on one of AXIS_ORIENTATIONS, exactly, and the
datasets (visuomotor and GR-ConvNet) render it there without physics. A trial settles its scene
under physics first, so a shape drawn balanced on an edge or a tip falls over before the camera
sees it. This drops each shape alone in each orientation on the table (no nudge, SETTLE_S of
physics, the project's object SDF) and reports how far it turned: a lower bound on how often a
dataset's pose is one a trial never shows (a nudge would also roll the round ones).

    .venv/bin/python benchmarks/procedural_rest.py   # writes benchmarks/procedural_rest.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


SETTLE_S = 1.5
TURNED_DEG = 5.0  # as the hold tables' match of a settled pose to an orientation


def settle_turns(model, rpys) -> list[float]:
    """Degrees each orientation turned, the shape dropped alone from its resting pose (core.mesh_import's
    settle, at a 2-ms step for SETTLE_S)."""
    from drake_grasp.core import assets
    from drake_grasp.core.mesh_import import settle_alone
    from drake_grasp.core.scene import resting_pose

    poses = [resting_pose(model, rpy, 0.0, (0.0, 0.0)) for rpy in rpys]
    return [turn for turn, _slide in settle_alone(assets.object_sdf(model), poses, SETTLE_S, time_step=0.002)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("procedural_rest.json"))
    args = ap.parse_args(argv)
    from drake_grasp.core.scene import AXIS_ORIENTATIONS
    from drake_grasp.core.shapes import procedural_shapes, split_shapes

    train, held = split_shapes(procedural_shapes())
    t0 = time.time()
    rows = []
    for split, shapes in (("train", train), ("held_out", held)):
        for m in shapes:
            for k, turn in enumerate(settle_turns(m, AXIS_ORIENTATIONS)):
                rows.append({"shape": m.name, "split": split, "orientation": k, "rpy": list(AXIS_ORIENTATIONS[k]),
                             "turn_deg": round(turn, 2)})
    summary = {}
    for split in ("train", "held_out"):
        r = [x for x in rows if x["split"] == split]
        summary[split] = {"placements": len(r), "turned": sum(x["turn_deg"] > TURNED_DEG for x in r)}
    cats = sorted({x["shape"].rsplit("_", 1)[0] for x in rows})
    by_cat = {c: f"{sum(x['turn_deg'] > TURNED_DEG for x in rows if x['shape'].rsplit('_', 1)[0] == c)}"
                 f"/{sum(x['shape'].rsplit('_', 1)[0] == c for x in rows)}" for c in cats}
    result = {"settle_s": SETTLE_S, "turned_deg": TURNED_DEG, "wall_s": round(time.time() - t0, 1),
              "summary": summary, "by_category": by_cat, "rows": rows}
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    for split, s in summary.items():
        print(f"{split}: {s['turned']} of {s['placements']} placements turned more than {TURNED_DEG:g} deg")
    print("by category:", ", ".join(f"{c} {v}" for c, v in by_cat.items()))
    print(f"{result['wall_s']:.0f} s; {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
