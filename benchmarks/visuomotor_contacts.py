"""One stored visuomotor trial replayed with a log of its grasp motion: every 0.05 s from the
descent on, the phase, the TCP pose, the gripper's opening, the position of each object and every
contact (which geometries touch, where, with what force). The approach is the same as the stored
trial's (trial seeds derive from seed 0, scenario and trial, as the protocol's; the network is the
one that drove the stored campaign, found in models/ by the SHA-256s --store's config records), so
this shows how a failure came about.

    python benchmarks/visuomotor_contacts.py --scenario single --trial 332 --store results/visuomotor_m2h
    python benchmarks/visuomotor_contacts.py --scenario clutter --motion-noise --trial 17
"""

import argparse

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_grasp.visuomotor.controller import Phase
from drake_grasp.visuomotor import trial as E
from visuomotor_close import replay_weights  # the benchmarks' folder is on the path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="single", choices=E.SCENARIOS)
    ap.add_argument("--method", default="ctr", choices=E.METHODS)
    ap.add_argument("--motion-noise", action="store_true")
    ap.add_argument("--trial", type=int, required=True)
    ap.add_argument("--store", default="results/visuomotor_m2h2", help="the results folder holding the trial's campaign")
    ap.add_argument("--weights", nargs="+", default=None,
                    help="the network(s) driving the loop (default: those in models/ that drove the stored campaign)")
    args = ap.parse_args(argv)
    args.weights = replay_weights(args, args.method)
    spec = E.visuomotor_specs(args.scenario, args.method, args.trial + 1, motion_noise=args.motion_noise,
                              weights=args.weights)[args.trial]
    system = E.build_visuomotor_diagram(spec, E.default_model(args.weights) if args.method != "gpd" else None)
    context, station, ctrl = system.context, system.station, system.controller
    sim = Simulator(system.diagram, context)
    sim.Initialize()
    status = ctrl.GetOutputPort("status")
    plant_ctx = lambda: station.plant.GetMyContextFromRoot(context)  # noqa: E731
    inspector = station.scene_graph.model_inspector()
    while context.get_time() < E.MAX_SIM_S:
        sim.AdvanceTo(context.get_time() + 0.05)
        st = status.Eval(ctrl.GetMyContextFromRoot(context))
        if st.phase < Phase.DESCEND:
            continue
        hand = E._actual_hand(station, context)
        q = station.plant.GetPositions(plant_ctx(), station.gripper)[0]
        objs = {p.key: np.round(station.plant.EvalBodyPoseInWorld(plant_ctx(), station.object_body(p.key)).translation(), 4)
                for p in system.placed}
        print(f"t {context.get_time():5.2f} {st.phase.name:7s} tcp {np.round(hand, 4)} descend_to {st.descend_to:.4f} "
              f"gripper q {q:.4f} objects {objs}")
        cr = station.diagram.GetOutputPort("contact_results").Eval(station.diagram.GetMyContextFromRoot(context))
        for i in range(cr.num_hydroelastic_contacts()):
            info = cr.hydroelastic_contact_info(i)
            cs = info.contact_surface()
            print(f"    {inspector.GetName(cs.id_M())} / {inspector.GetName(cs.id_N())} at {np.round(cs.centroid(), 4)} "
                  f"force {np.round(info.F_Ac_W().translational(), 2)} N")
        for i in range(cr.num_point_pair_contacts()):
            info = cr.point_pair_contact_info(i)
            print(f"    {station.plant.get_body(info.bodyA_index()).name()} / {station.plant.get_body(info.bodyB_index()).name()} "
                  f"at {np.round(info.contact_point(), 4)} force {np.round(info.contact_force(), 2)} N")
        if st.phase == Phase.DONE:
            break


if __name__ == "__main__":
    main()
