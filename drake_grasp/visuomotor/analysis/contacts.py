"""One stored visuomotor trial replayed with a log of its grasp motion: every 0.05 s from the
descent on, the phase, the TCP pose, the gripper's opening, the position of each object and every
contact (which geometries touch, where, with what force). The approach is the stored trial's (the
stored campaign's config and seeds; the network that drove it, found in models/ by the SHA-256s its
config records), so this shows how a failure came about.

    python -m drake_grasp.visuomotor.analysis.contacts --scenario single --trial 332
    python -m drake_grasp.visuomotor.analysis.contacts --scenario clutter --motion-noise --trial 17

clutter-moving's push is not replayed (the log steps the simulation itself).
"""

from __future__ import annotations

import argparse

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_grasp.core.paths import CANONICAL_VISUOMOTOR_STORE
from drake_grasp.visuomotor.analysis.replay import replay_specs
from drake_grasp.visuomotor.controller import Phase
from drake_grasp.visuomotor.trial import MAX_SIM_S, METHODS, SCENARIOS, build_visuomotor_diagram


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="single", choices=SCENARIOS)
    ap.add_argument("--method", default="ctr", choices=METHODS)
    ap.add_argument("--motion-noise", action="store_true")
    ap.add_argument("--trial", type=int, required=True)
    ap.add_argument("--store", default=str(CANONICAL_VISUOMOTOR_STORE),
                    help="the results folder holding the trial's campaign (default: the default pair's canonical store)")
    ap.add_argument("--weights", nargs="+", default=None,
                    help="the network(s) driving the loop (default: those in models/ that drove the stored campaign)")
    args = ap.parse_args(argv)
    spec = replay_specs(args, args.method)[args.trial]
    system = build_visuomotor_diagram(spec)
    context, station, ctrl = system.context, system.station, system.controller
    sim = Simulator(system.diagram, context)
    sim.Initialize()
    plant = station.plant
    inspector = station.scene_graph.model_inspector()
    # a log every 0.05 s (the trial's own run ends on its monitor; this one reads along)
    while context.get_time() < MAX_SIM_S:
        sim.AdvanceTo(context.get_time() + 0.05)
        st = ctrl.status(ctrl.GetMyContextFromRoot(context))
        if st.phase < Phase.DESCEND:
            continue
        plant_ctx = plant.GetMyContextFromRoot(context)
        hand = system.actual_hand(context)
        objs = {p.key: np.round(plant.EvalBodyPoseInWorld(plant_ctx, station.object_body(p.key)).translation(), 4)
                for p in system.placed}
        print(f"t {context.get_time():5.2f} {st.phase.name:7s} tcp {np.round(hand, 4)} descend_to {st.descend_to:.4f} "
              f"gripper q {system.gripper_q(context):.4f} objects {objs}")
        cr = station.diagram.GetOutputPort("contact_results").Eval(station.diagram.GetMyContextFromRoot(context))
        for i in range(cr.num_hydroelastic_contacts()):
            info = cr.hydroelastic_contact_info(i)
            cs = info.contact_surface()
            print(f"    {inspector.GetName(cs.id_M())} / {inspector.GetName(cs.id_N())} at {np.round(cs.centroid(), 4)} "
                  f"force {np.round(info.F_Ac_W().translational(), 2)} N")
        for i in range(cr.num_point_pair_contacts()):
            info = cr.point_pair_contact_info(i)
            print(f"    {plant.get_body(info.bodyA_index()).name()} / {plant.get_body(info.bodyB_index()).name()} "
                  f"at {np.round(info.contact_point(), 4)} force {np.round(info.contact_force(), 2)} N")
        if st.phase == Phase.DONE:
            break


if __name__ == "__main__":
    main()
