"""The whole Niryo GR-ConvNet pipeline for one trial, every stage wired in one Drake diagram.

    python examples/niryo_pipeline.py [--object drill] [--pose 0] [--gdp left]

    PickPlanner: MOVE_TO_GDP (joint space) -> WAIT, then `perceive`
      FrameGrabber        one RGB-D frame from the wrist camera, held for every stage
      ArucoCalibrator     X_WC and the workspace-centre pixel from the markers
      GraspDetector       GR-ConvNet on the 224x224 crop -> ranked grasp rectangles
      GraspPoseEstimator  image -> camera -> world (equation 1)
      GraspSelector       the first grasp whose pre-grasp and grasp have an IK solution
    -> pre-grasp, grasp, close, lift, stability sweep, place, open, home; OutcomeMonitor judges.
"""

import argparse

from drake_grasp.niryo.trial import TrialSpec, build_niryo_diagram, run_niryo_trial, trial_scenario


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--object", default="cube")
    ap.add_argument("--pose", type=int, default=0)
    ap.add_argument("--gdp", default="perpendicular", choices=["perpendicular", "right", "left"])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    spec = TrialSpec(args.object, args.pose, args.gdp, trial=0, seed=args.seed)
    # The diagram run_niryo_trial simulates; built here only to list its systems.
    from drake_grasp.niryo.trial import default_model

    system = build_niryo_diagram(trial_scenario(spec), spec.gdp, default_model())
    print("systems:", [s.get_name() for s in system.diagram.GetSystems()])

    # One trial: simulated until a stage fails, the monitor judges a failure, or the planner is done.
    record = run_niryo_trial(spec, image_out="runs/niryo_pipeline.png")
    print(f"{record.object} [{record.pose}] from {record.gdp}: success={record.success} "
          f"completed={record.completed} failure={record.failure}; inference {record.inference_ms:.0f} ms, "
          f"6-DOF pose generation {record.pose_generation_ms:.0f} ms; image runs/niryo_pipeline.png")
    return record


if __name__ == "__main__":
    main()
