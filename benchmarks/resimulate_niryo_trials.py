"""Stored Niryo trials run again from their specs and seeds, with the grasp each one executes.

    python benchmarks/resimulate_niryo_trials.py STORE_DIR PREFIX [--weights W] [--heights]

Every trial of STORE_DIR's GR-ConvNet campaign whose key starts with PREFIX (e.g.
torus/0/perpendicular/) is re-simulated with the campaign's trial config and GR-ConvNet weights W
(default: the shipped file): its outcome beside the stored one, the executed grasp's TCP
position, closing axis and planned width, and the object's slip against the pads. --heights also
prints, for the first-ranked grasp, what the vertical grasp's height rule saw
(niryo.heights.widest_height's inputs: the top, the reach, and each side's point count and
outermost extent). Imported objects need DRAKE_GRASP_OBJECTS.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from drake_grasp.core.store import ResultsStore


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("store")
    p.add_argument("prefix")
    p.add_argument("--weights", default=None)
    p.add_argument("--heights", action="store_true")
    a = p.parse_args(argv)
    import drake_grasp.niryo.detector as detector
    from drake_grasp.niryo.heights import widest_height
    from drake_grasp.niryo.trial import TrialConfig, TrialSpec, default_model, run_niryo_trial

    store = ResultsStore(Path(a.store) / "results.sqlite", readonly=True)
    try:
        config = store.config("niryo") or {}
        rows = [(json.loads(s), json.loads(r)) for k, s, r, _ in store.rows("niryo") if k.startswith(a.prefix)]
    finally:
        store.close()
    calls = []
    if a.heights:  # the rule's inputs, in the order the pose estimator asks (rank order)
        rule = detector.tcp_height
        detector.tcp_height = lambda top, depth, s, h, reach, r: calls.append((top, s, h, reach)) or rule(
            top, depth, s, h, reach, r)
    out = []
    for spec, stored in rows:
        calls.clear()
        rec = run_niryo_trial(TrialSpec(**spec), model=default_model(weights=a.weights),
                              config=TrialConfig.from_config(config.get("trial"))).to_dict()
        angle = math.degrees(math.atan2(rec["grasp_axis"][1], rec["grasp_axis"][0])) if rec["grasp_axis"] else None
        print(f"{rec['key']}: stored {stored['failure'] or 'ok'}, now {rec['failure'] or 'ok'}; TCP {rec['grasp_xyz']} "
              f"axis {angle if angle is None else round(angle, 1)} deg, width {rec['grasp_width_m']} m, slip "
              f"{rec['slip_mm'] if rec['slip_mm'] is None else round(rec['slip_mm'], 1)} mm", flush=True)
        if calls:
            top, s, h, reach = calls[0]
            s = np.asarray(s, float)
            sides = ", ".join(f"{name} {int(m.sum())} points out to {np.abs(s[m]).max() * 100:.1f} cm"
                              for name, m in (("+", s > 0), ("-", s < 0)) if m.any())
            widest = widest_height(s, h, reach)
            print(f"    first-ranked grasp: top {top * 100:.2f} cm, reach {reach * 100:.2f} cm; {sides}; widest "
                  + ("declined" if math.isinf(widest) else f"{widest * 100:.2f} cm"), flush=True)
        out.append(rec)
    return out


if __name__ == "__main__":
    main()
