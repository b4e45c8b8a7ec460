"""One closed-loop visuomotor trial (Viereck, ten Pas, Platt), built and run step by step.

    python examples/visuomotor_grasp.py [--scenario single|clutter|clutter-moving]
                                        [--method ctr|reg|reg+ctr|gpd|oracle] [--motion-noise] [--seed N]
                                        [--config study.yaml]

A UR5e with the parallel-jaw gripper and a 64x64 wrist depth camera starts 45 cm above the
objects. Every 0.1 s the controller takes a depth image, scores sampled hand offsets with the
cost-to-go network, moves toward the best one and a step down; 12 cm from the object it runs a
fixed grasp motion. Physics decides whether the object came up with the hand.
"""

import argparse

from pydrake.systems.analysis import Simulator

from drake_grasp.visuomotor.config import load_config
from drake_grasp.visuomotor.controller import Phase
from drake_grasp.visuomotor.trial import build_visuomotor_diagram, simulate_trial, visuomotor_specs


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="single", choices=["single", "clutter", "clutter-moving"])
    ap.add_argument("--method", default="ctr", choices=["ctr", "reg", "reg+ctr", "gpd", "oracle"])
    ap.add_argument("--motion-noise", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", default=None, help="a VisuomotorConfig YAML file (the controller's and policy's fields)")
    args = ap.parse_args(argv)
    config = load_config(args.config)
    spec = visuomotor_specs(args.scenario, args.method, 1, args.seed, config.iterations, args.motion_noise,
                            config=config)[0]

    # 1. The diagram: station <- differential IK <- VisuomotorController (camera image in).
    system = build_visuomotor_diagram(spec)
    print("objects:", [p.key for p in system.placed], "| systems:",
          [s.get_name() for s in system.diagram.GetSystems()])

    # 2. Watch the controller's state (it lives in the Context) while the physics runs.
    sim = Simulator(system.diagram, system.context)
    ctrl_ctx = system.controller.GetMyContextFromRoot(system.context)
    status = system.controller.GetOutputPort("status")
    while status.Eval(ctrl_ctx).phase != Phase.DONE and system.context.get_time() < 15.0:
        sim.AdvanceTo(system.context.get_time() + 1.0)
        s = status.Eval(ctrl_ctx)
        print(f"t={system.context.get_time():4.1f} s  {s.phase.name:<8} iteration {s.iteration:2d}  "
              f"object distance {s.last_distance * 100:5.1f} cm")

    # 3. The same trial as a campaign runs it, from a fresh Context of the same diagram: the
    #    OutcomeMonitor judges it from the physics, a Simulator monitor ends the run.
    rec = simulate_trial(system, system.new_context()).record
    print(f"success: {rec.success} (held {rec.held}); distance to the closest true grasp "
          f"{rec.init_distance_m * 100:.1f} cm at the start, {rec.final_distance_m * 100:.1f} cm at the end")
    return rec.to_dict()


if __name__ == "__main__":
    main()
