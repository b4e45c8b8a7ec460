"""One scripted pick of the cube, wired by hand so every stage of the diagram is visible.

    python examples/scripted_pick.py [--object cube] [--meshcat]

The station (plant, scene graph, wrist camera) comes from a typed scenario; the grasp comes from the
object's known geometry; the outcome is judged by the OutcomeMonitor from the simulated physics.
"""

import argparse

from drake_grasp.niryo.pick import build_pick_diagram, simulate_pick
from drake_grasp.core.scenario import load_scenario

SCENARIO = """
objects:
  - name: {name}        # a catalogue object
    xy: [0.27, 0.01]    # world x, y (m): must lie in the 15 cm workspace around (0.26, 0)
    yaw_deg: 20
camera:
  enabled: false        # this pick needs no image: skip the renderer
"""


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--object", default="cube")
    ap.add_argument("--meshcat", action="store_true")
    args = ap.parse_args(argv)

    scenario = load_scenario(data=SCENARIO.format(name=args.object))
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    # station + differential IK + PickPlanner + ArmCommandSelector + OutcomeMonitor
    system = build_pick_diagram(scenario, meshcat=meshcat)
    print("diagram:", [s.get_name() for s in system.diagram.GetSystems()])

    # runs until the monitor has judged the trial or the planner reaches DONE
    simulator, context, outcome = simulate_pick(system)
    print(f"t = {context.get_time():.2f} s  success={outcome.success}  completed={outcome.completed}  "
          f"failure={outcome.failure}  lifted={outcome.lift_height}  slip={outcome.slip_mm} mm")
    return outcome


if __name__ == "__main__":
    main()
