"""Render a scene from the perpendicular grasp detection pose, calibrate, detect grasps with
GR-ConvNet and turn them into world grasp poses, using the LeafSystems with fixed inputs.

    python examples/detect_grasps.py [--object cube] [--gdp perpendicular] [--out runs/detect.png]
"""

import argparse
from pathlib import Path

import cv2
import numpy as np
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_grasp.niryo.detector import GraspDetector, GraspPoseEstimator, draw_grasps
from drake_grasp.niryo.aruco import calibrate, marker_specs
from drake_grasp.niryo.gdp import capture_at_gdp
from drake_grasp.core.scenario import scenario_for_object


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--object", default="cube")
    ap.add_argument("--gdp", default="perpendicular")
    ap.add_argument("--out", default="runs/detect.png")
    args = ap.parse_args(argv)

    scenario = scenario_for_object(args.object)
    scenario.camera.depth_noise = True
    # 1. the arm moves to the GDP in the physics sim and the wrist camera renders one frame
    cap = capture_at_gdp(args.gdp, scenario)
    # 2. ArUco calibration: camera extrinsics and the workspace-centre pixel
    cal = calibrate(cap.rgb, cap.depth, cap.camera, marker_specs(scenario), [*scenario.workspace.center, 0.0])
    assert cal.found, cal.reason

    # 3. GraspDetector: fixed image inputs, inference in an update (detect_now)
    det = GraspDetector(cap.camera)
    dctx = det.CreateDefaultContext()
    rgba = ImageRgba8U(cap.camera.width, cap.camera.height)
    rgba.mutable_data[:, :, :3], rgba.mutable_data[:, :, 3] = cap.rgb, 255
    depth = ImageDepth32F(cap.camera.width, cap.camera.height)
    depth.mutable_data[:, :, 0] = cap.depth
    det.GetInputPort("rgb_image").FixValue(dctx, rgba)
    det.GetInputPort("depth_image").FixValue(dctx, depth)
    det.GetInputPort("workspace_center_px").FixValue(dctx, cal.workspace_center_px)
    detection = det.detect_now(dctx)
    grasps = det.GetOutputPort("grasps").Eval(dctx)

    # 4. GraspPoseEstimator: image -> camera -> world (equation 1)
    est = GraspPoseEstimator(cap.camera)
    ectx = est.CreateDefaultContext()
    est.GetInputPort("grasps").FixValue(ectx, grasps)
    est.GetInputPort("X_WC").FixValue(ectx, cal.X_WC)
    poses = est.GetOutputPort("grasp_poses").Eval(ectx)

    print(f"inference {detection.inference_ms:.1f} ms, {len(grasps)} grasps")
    for k, (g, G) in enumerate(zip(grasps, poses), 1):
        print(f"{k}. q={g.rect.quality:.2f} at ({g.rect.x:.0f}, {g.rect.y:.0f}) px -> "
              f"X_WG.xyz = {np.round(G.X_WG.translation(), 3)}, opening {G.width * 100:.1f} cm")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(args.out, draw_grasps(cap.rgb, grasps))
    print(f"drawn in {args.out}")
    return grasps, poses


if __name__ == "__main__":
    main()
