"""Plug your own grasp detector into the Niryo pipeline (docs/objects.md, "The detector interface").

A detector is any object with `name`, `identity()` and `detect(rgb, depth, camera, center_px)`
returning ranked grasps in the image (drake_grasp.niryo.detectors.GraspDetectorProtocol). This file
lives outside the package; the pipeline imports it by reference:

    PYTHONPATH=examples drake-grasp experiment niryo --objects cube --gdps perpendicular --trials 1 \
        --detector custom_detector:make_detector --out runs/custom

or run this file for one trial:  python examples/custom_detector.py --object cube

The detector here is deliberately simple: it takes the nearest surface point in the crop around the
workspace centre (the top of the object) and proposes a grasp there at four closing angles, the
widest opening first; depths are read from the depth image by `detected_grasp`.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from drake_grasp.niryo.detectors import detected_grasp
from drake_grasp.niryo.rectangles import GraspRectangle


class TopPointDetector:
    name = "top_point"

    def __init__(self, crop_px: int = 200, opening_m: float = 0.08):
        self.crop_px, self.opening_m = crop_px, opening_m

    def identity(self) -> dict:  # what decides the outputs: recorded in the campaign config
        return {"name": self.name, "crop_px": self.crop_px, "opening_m": self.opening_m}

    def detect(self, rgb, depth, camera, center_px):
        d = np.asarray(depth, dtype=np.float32)
        h = self.crop_px // 2
        u0, v0 = int(center_px[0]), int(center_px[1])
        crop = d[max(v0 - h, 0):v0 + h, max(u0 - h, 0):u0 + h]
        valid = np.isfinite(crop) & (crop > 0)
        if not valid.any():
            return []
        near = np.where(valid, crop, np.inf)
        # the centroid of the pixels within 1 cm of the nearest one: the object's top
        vs, us = np.nonzero(near < near.min() + 0.01)
        u, v = us.mean() + max(u0 - h, 0), vs.mean() + max(v0 - h, 0)
        z = float(near.min())
        width_px = self.opening_m * camera.fx / z
        jaw_px = 0.02 * camera.fx / z
        grasps = []
        for k, angle in enumerate((0.0, math.pi / 2, math.pi / 4, -math.pi / 4)):
            g = detected_grasp(GraspRectangle(float(u), float(v), angle, width_px, jaw_px, 1.0 - 0.1 * k), d)
            if g is not None:
                grasps.append(g)
        return grasps


def make_detector():
    """The factory `--detector custom_detector:make_detector` calls (no arguments)."""
    return TopPointDetector()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--object", default="cube", help="catalogue object or object library entry")
    ap.add_argument("--pose", type=int, default=0)
    args = ap.parse_args(argv)
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))  # so workers import it by name too
    from drake_grasp.niryo.trial import TrialSpec, run_niryo_trial

    rec = run_niryo_trial(TrialSpec(args.object, args.pose, "perpendicular", 0, 1, "vertical",
                                    "custom_detector:make_detector"))
    print(f"{rec.object} [{rec.pose}] with {TopPointDetector.name}: success {rec.success}, completed {rec.completed}, "
          f"failure {rec.failure}, {rec.grasps_detected} grasps")
    return rec


if __name__ == "__main__":
    main()
