"""The visuomotor cell and closed loop in physics: camera, stop distance, oracle, noise, movement."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform

from drake_grasp.visuomotor.config import ControllerConfig, PolicyConfig
from drake_grasp.visuomotor.controller import object_distance, table_distance
from drake_grasp.visuomotor.dataset import hand_rotation
from drake_grasp.visuomotor.policies import NetworkPolicy, Observation
from drake_grasp.visuomotor.trial import VisuomotorSpec, run_visuomotor_trial, visuomotor_specs
from drake_grasp.visuomotor.station import (
    CAMERA_BEHIND_TCP,
    make_ur5e_station,
    set_arm_positions,
    solve_arm_for_tcp,
    visuomotor_scenario,
)

STOP_DISTANCE = ControllerConfig().stop_distance_m


def test_wrist_camera_sees_the_table_not_the_gripper():
    station = make_ur5e_station([], visuomotor_scenario(depth_noise=False))
    ctx = station.diagram.CreateDefaultContext()
    X = RigidTransform(hand_rotation(0.4), [0.32, 0.10, 0.20])  # the whole view on the table
    q = solve_arm_for_tcp(X)
    set_arm_positions(station, ctx, q)
    tcp = station.diagram.GetOutputPort("tcp.pose").Eval(ctx)
    assert np.allclose(tcp.translation(), X.translation(), atol=2e-3)
    depth = station.diagram.GetOutputPort("camera.depth_image").Eval(ctx).data[:, :, 0]
    # every pixel sees the table (the fingers are not rendered), the centre straight below
    assert np.all(np.isfinite(depth))
    assert depth[32, 32] == pytest.approx(0.20 + CAMERA_BEHIND_TCP, abs=2e-3)


def test_bad_spec_is_refused():
    with pytest.raises(ValueError, match="scenario 'tabletop'"):
        VisuomotorSpec("tabletop", "ctr", 0, 1).validate()
    with pytest.raises(ValueError, match="method 'dex'"):
        visuomotor_specs("single", "dex", 2)


def test_object_distance_ignores_missing_pixels():
    d = np.full((64, 64), 0.3, np.float32)
    d[30:34, 30:34] = 0.0
    d[24:30, 24:30] = 0.2  # 36 px: more than 5 % of the central window
    assert object_distance(d) == pytest.approx(0.2)
    assert math.isinf(object_distance(np.zeros((64, 64))))


def test_table_distance_is_the_far_plane_near_where_the_table_is_believed():
    d = np.full((64, 64), 0.200, np.float32)  # the table, 20 cm below the camera
    d[10:50, 10:50] = 0.185  # a low object (1.5 cm) over 40 % of the view
    d[20:30, 20:30] = 0.10  # and a tall one
    d[0:4, :] = 0.0  # missing pixels
    # the believed pose off by 2 cm either way: the table is found where it is
    for believed in (0.18, 0.20, 0.22):
        assert table_distance(d, believed) == pytest.approx(0.200, abs=1e-4)
    # nothing in the band (the view covered by an object): the believed distance is kept
    assert table_distance(np.full((64, 64), 0.10, np.float32), 0.20) == pytest.approx(0.20)
    assert table_distance(np.zeros((64, 64), np.float32), 0.20) == pytest.approx(0.20)


@pytest.mark.slow
def test_oracle_closed_loop_reaches_a_true_grasp_and_stops_at_12_cm():
    rec = run_visuomotor_trial(visuomotor_specs("single", "oracle", 1, seed=3)[0]).to_dict()
    assert rec["stop"] == "distance"
    assert STOP_DISTANCE - 0.02 < rec["stop_distance_m"] <= STOP_DISTANCE
    assert rec["final_distance_m"] < 0.01 < rec["init_distance_m"] or rec["final_distance_m"] < 0.005
    assert rec["success"], rec["lifts"]
    assert rec["believed_error_m"] < 0.002  # no noise: the arm is where the controller thinks


@pytest.mark.slow
def test_motion_noise_moves_the_arm_away_from_its_belief():
    clean = run_visuomotor_trial(visuomotor_specs("single", "gpd", 1, seed=5)[0]).to_dict()
    noisy = run_visuomotor_trial(visuomotor_specs("single", "gpd", 1, seed=5, motion_noise=True)[0]).to_dict()
    # measured on the plant: the TCP's actual pose against the integral of the commands
    assert clean["believed_error_m"] < 0.002
    assert noisy["believed_error_m"] > 0.004


@pytest.mark.slow
def test_clutter_moving_moves_the_target_in_the_plant():
    rec = run_visuomotor_trial(visuomotor_specs("clutter-moving", "oracle", 1, seed=2)[0]).to_dict()
    assert len(rec["objects"]) == 5
    assert rec["moved"] is not None
    assert rec["moved"]["displacement_in_plant_m"] > 0.025


def test_cli_names_bad_input(tmp_path, capsys):
    from drake_grasp.cli.app import main

    assert main(["experiment", "visuomotor", "--iterations", "0", "--trials", "2", "--out", str(tmp_path)]) == 2
    assert "argument --iterations: must be >= 1, not 0" in capsys.readouterr().err
    assert main(["train", "visuomotor", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "w.pt")]) == 2
    assert "no chunk_*.npz files" in capsys.readouterr().err
    assert main(["eval", "visuomotor", "--data", str(tmp_path), "--weights", str(tmp_path / "w.pt")]) == 2
    assert "weights file not found" in capsys.readouterr().err


@pytest.mark.slow
def test_campaign_is_resumable_and_plots(tmp_path):
    from drake_grasp.core.store import StoreError
    from drake_grasp.visuomotor.trial import run_campaign, summarise
    from drake_grasp.visuomotor.report import make_report

    specs = visuomotor_specs("single", "oracle", 2, seed=7)
    first = run_campaign(specs[:1], tmp_path, workers=1, progress=False)
    with pytest.raises(StoreError, match="--resume"):
        run_campaign(specs, tmp_path, workers=1, progress=False)
    both = run_campaign(specs, tmp_path, workers=1, resume=True, progress=False)
    assert [r["key"] for r in both] == [s.key for s in specs]
    assert both[0] == first[0]  # the finished trial was kept, not rerun
    s = summarise(both)
    assert s["trials"] == 2 and s["errors"] == 0
    rep = make_report(tmp_path)
    assert (tmp_path / "success.md").exists() and rep["rows"][0]["trials"] == 2


def test_clutter_scene_settles_before_the_trial():
    """A shape drawn balanced on its tip falls over before the trial, and the trial then starts
    from a scene at rest (asserted on the plant: a further second of physics moves nothing)."""
    from pydrake.systems.analysis import Simulator

    from drake_grasp.visuomotor.trial import build_visuomotor_diagram, trial_scene
    from drake_grasp.visuomotor.station import hold_arm

    spec = VisuomotorSpec("clutter", "oracle", 0, seed=3554505612)  # an ellipsoid drawn standing on its tip
    drawn = {p.key: p.X_WO for p in trial_scene(spec)[0]}
    system = build_visuomotor_diagram(spec)
    settled = {p.key: p.X_WO for p in system.placed}
    assert drawn["ellipsoid_04"][2, 3] - settled["ellipsoid_04"][2, 3] > 0.005  # it lay down
    station = system.station
    sd = station.diagram
    ctx = sd.CreateDefaultContext()
    plant_ctx = sd.GetMutableSubsystemContext(station.plant, ctx)
    trial_plant_ctx = station.plant.GetMyContextFromRoot(system.context)
    station.plant.SetPositions(plant_ctx, station.plant.GetPositions(trial_plant_ctx))
    hold_arm(station, ctx, station.plant.GetPositions(trial_plant_ctx, station.arm))
    Simulator(sd, ctx).AdvanceTo(1.0)
    for key, X in settled.items():
        now = station.plant.EvalBodyPoseInWorld(plant_ctx, station.object_body(key)).translation()
        assert np.linalg.norm(now - X[:3, 3]) < 0.003, key


class _StandIn:
    """A stand-in cost network: `predict(depth, offsets, symmetric)`; `predictor` as the real one's."""

    def predictor(self, depth, symmetric=False):
        return lambda offsets: self.predict(depth, offsets, symmetric)


class _TwoGrasps(_StandIn):
    """A stand-in cost network: the distance to the nearer of two world grasps A and B, B's made
    `bias` dearer (set by the test per image); A may be taken away."""

    def __init__(self, hand, A, B):
        self.hand, self.A, self.B, self.bias, self.A_gone = np.asarray(hand), np.asarray(A), np.asarray(B), 0.0, False

    def predict(self, depth, offsets, symmetric=False):
        from drake_grasp.visuomotor.cost import compose, hand_distance

        p = compose(self.hand[:3], offsets)
        a = hand_distance(p, self.A[None])[:, 0] + (0.2 if self.A_gone else 0.0)
        return np.minimum(a, hand_distance(p, self.B[None])[:, 0] + self.bias)


def _observe(depth, hand, k):
    return Observation(depth, np.asarray(hand, float), k, object_distance(depth), STOP_DISTANCE)


def _goals(policy, model, depth, biases, gone_after=None):
    from drake_grasp.visuomotor.cost import compose

    out, memory, rng = [], policy.initial_state(), np.random.default_rng(0)
    for k, b in enumerate(biases):
        model.bias, model.A_gone = b, gone_after is not None and k >= gone_after
        off, memory = policy.choose(_observe(depth, model.hand, k), memory, rng)
        out.append(compose(model.hand[:3], off[None])[0])
    return np.array(out)


def test_network_policy_commits_to_a_goal_and_gives_it_up_when_it_goes():
    LATE_SWITCH, SWITCH_MARGIN = PolicyConfig().late_switch_m, PolicyConfig().switch_margin_m
    hand = np.array([0.0, 0.0, 0.0, 0.3])
    A, B = [0.03, 0.0, 0.0], [-0.03, 0.0, 0.0]
    model = _TwoGrasps(hand, A, B)
    far = np.full((64, 64), STOP_DISTANCE + LATE_SWITCH + 0.1, np.float32)
    # A and B win in turn by less than the margin: the pure argmin flips, the policy does not
    flip = [-0.4 * SWITCH_MARGIN, 0.4 * SWITCH_MARGIN] * 5
    plain = _goals(NetworkPolicy(model, PolicyConfig(switch_margin_m=0.0)), model, far, flip)
    assert len({int(g[0] > 0) for g in plain}) == 2
    committed = _goals(NetworkPolicy(model), model, far, flip)
    assert np.all(np.abs(committed[:, 0] - committed[0, 0]) < 0.01), committed
    # committed to A (B dearer at first), then A is taken away (its cost rises by far more than
    # the margin): the policy jumps to B with the first image after
    first_a = [0.4 * SWITCH_MARGIN] * 3 + [0.0] * 3
    gone = _goals(NetworkPolicy(model), model, far, first_a, gone_after=3)
    assert gone[2, 0] > 0.02 and gone[3, 0] < -0.02, gone
    # near the stop there is no jump: the goal is only refined about where it was
    near = np.full((64, 64), STOP_DISTANCE + LATE_SWITCH - 0.01, np.float32)
    late = _goals(NetworkPolicy(model), model, near, first_a, gone_after=3)
    assert late[2, 0] > 0.02 and late[3, 0] > 0.015, late


def test_network_campaigns_are_tied_to_their_weights(tmp_path):
    from drake_grasp.core.store import ResultsStore, StoreError
    from drake_grasp.visuomotor.trial import campaign_config
    from drake_grasp.visuomotor.costtogo import CostToGoNet, save_model

    import torch

    torch.manual_seed(0)
    save_model(CostToGoNet(), tmp_path / "a.pt")
    save_model(CostToGoNet(), tmp_path / "b.pt")  # other random weights
    ctr = visuomotor_specs("clutter", "ctr", 3)
    a, b = campaign_config(ctr, tmp_path / "a.pt"), campaign_config(ctr, tmp_path / "b.pt")
    assert a["weights_sha256"] != b["weights_sha256"]
    assert "weights_sha256" not in campaign_config(visuomotor_specs("clutter", "gpd", 3))
    # --weights: every spec carries the file, the config its SHA-256, a worker loads it by path
    from drake_grasp.visuomotor.trial import default_model

    with_b = visuomotor_specs("clutter", "ctr", 3, weights=tmp_path / "b.pt")
    assert {s.weights for s in with_b} == {(str(tmp_path / "b.pt"),)}
    assert campaign_config(with_b, with_b[0].weights) == b
    wb = CostToGoNet()
    wb.load_state_dict(torch.load(tmp_path / "b.pt", weights_only=True))
    got = default_model(with_b[0].weights).state_dict()
    assert all(torch.equal(got[k], v) for k, v in wb.state_dict().items())
    # several files: the larger of their predictions (policy.ensemble), both SHA-256s and the
    # combination in the config
    both = visuomotor_specs("clutter", "ctr", 3, weights=[tmp_path / "a.pt", tmp_path / "b.pt"])
    ens = default_model(both[0].weights)
    depth, offs = np.full((64, 64), 0.3, np.float32), np.random.default_rng(0).uniform(-0.05, 0.05, (5, 3))
    pa, pb = default_model(tmp_path / "a.pt").predict(depth, offs), default_model(tmp_path / "b.pt").predict(depth, offs)
    assert np.allclose(ens.predict(depth, offs), np.maximum(pa, pb))
    net = campaign_config(both, both[0].weights)
    assert net["weights_sha256"] == a["weights_sha256"] + b["weights_sha256"] and len(a["weights_sha256"]) == 1
    assert net["policy"]["ensemble"] == "max"
    # no --weights: the default pair
    pair = campaign_config(ctr)
    assert len(pair["weights_sha256"]) == 2 and pair["policy"]["ensemble"] == "max"
    with pytest.raises(ValueError, match="not found"):
        visuomotor_specs("clutter", "ctr", 3, weights=tmp_path / "c.pt")
    with pytest.raises(ValueError, match="network methods"):
        visuomotor_specs("clutter", "gpd", 3, weights=tmp_path / "a.pt")
    store = ResultsStore(tmp_path / "results.sqlite")
    store.register("visuomotor/clutter/ctr/clean", a)
    with pytest.raises(StoreError, match="another configuration"):
        store.register("visuomotor/clutter/ctr/clean", b)
    store.close()


class _ViewRelativeYaw(_StandIn):
    """A stand-in cost network that, whatever the scene, prefers grasps turned 40 degrees either way
    from the current view (by 0.5 cm; a symmetric object seen by an imperfect network) and the
    hand's own xy."""

    def predict(self, depth, offsets, symmetric=False):
        o = np.atleast_2d(offsets)
        off40 = np.minimum(np.abs(o[:, 2] - 0.7), np.abs(o[:, 2] + 0.7))
        return np.hypot(o[:, 0], o[:, 1]) + 0.005 * np.minimum(off40 / 0.7, 1.0) ** 2


def test_closed_loop_does_not_chase_a_view_relative_yaw():
    far = np.full((64, 64), 0.4, np.float32)

    def turned(turn_cost):
        policy = NetworkPolicy(_ViewRelativeYaw(), PolicyConfig(turn_cost_m_per_rad=turn_cost))
        hand, memory, rng = np.array([0.0, 0.0, 0.0, 0.3]), policy.initial_state(), np.random.default_rng(0)
        for k in range(40):
            off, memory = policy.choose(_observe(far, hand.copy(), k), memory, rng)
            hand[2] += ControllerConfig().gain * off[2]  # the hand turns as the controller steps
        return abs(hand[2])

    assert turned(0.0) > math.radians(120)  # without a cost for turning it winds round
    assert turned(0.01) < math.radians(20)


def test_comparison_table_puts_methods_side_by_side(tmp_path):
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.visuomotor.report import make_report

    store = ResultsStore(tmp_path / "results.sqlite")
    for method, version, wins in (("ctr", 2, 9), ("gpd", 1, 3)):
        name = f"visuomotor/clutter/{method}/noise"
        store.register(name, {"controller_version": version})
        for i in range(10):
            store.add(name, f"{name}/{i}", {}, {"success": i < wins, "final_distance_m": 0.01, "init_distance_m": 0.03,
                                                "failure": None if i < wins else "not_lifted"})
    store.close()
    make_report(tmp_path)
    text = (tmp_path / "comparison.md").read_text()
    header, _, row = text.splitlines()[:3]
    assert header.split(" | ")[2:4] == ["CTR", "GPD-style"]
    cells = row.split(" | ")
    assert cells[:2] == ["| clutter", "yes"]
    assert cells[2].startswith("90.0 % [") and cells[2].endswith("(10)")  # 9 of 10
    assert cells[3].startswith("30.0 % [") and cells[3].endswith("(10) (v1)")  # an older controller, marked
    assert "controller version N" in text


def test_a_campaign_stopped_before_its_first_trial_is_left_out_of_the_report(tmp_path):
    """An interrupted protocol registers the next campaign before any of its trials is stored; the
    report lists the campaigns that have trials and no empty "n/a" row."""
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.visuomotor.report import make_report

    store = ResultsStore(tmp_path / "results.sqlite")
    store.register("visuomotor/clutter/reg/clean", {"controller_version": 3})
    for i in range(4):
        store.add("visuomotor/clutter/reg/clean", f"clutter/reg/clean/{i}", {},
                  {"success": i < 3, "final_distance_m": 0.01, "init_distance_m": 0.03,
                   "failure": None if i < 3 else "not_lifted"})
    store.register("visuomotor/clutter/reg+ctr/clean", {"controller_version": 3})  # stopped here
    store.close()
    rep = make_report(tmp_path)
    assert [(r["method"], r["trials"]) for r in rep["rows"]] == [("reg", 4)]
    assert "n/a" not in (tmp_path / "success.md").read_text()


def test_compare_counts_scenes_won_and_lost_with_their_sign_test(tmp_path, capsys):
    """analysis.compare: the same trial numbers are the same scenes; a campaign registered without
    a trial is left out; p is the two-sided sign test of won against lost."""
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.visuomotor.analysis.compare import main

    camp = "visuomotor/clutter/reg/clean"
    for name, wins in (("a", [1, 1, 0, 0, 1, 0]), ("b", [1, 0, 1, 1, 1, 1])):
        store = ResultsStore(tmp_path / name / "results.sqlite")
        store.register(camp, {"controller_version": 3})
        for t, w in enumerate(wins):
            store.add(camp, f"clutter/reg/clean/{t}", {}, {"trial": t, "success": bool(w), "failure": None if w else "not_lifted"})
        store.register("visuomotor/clutter/reg+ctr/clean", {"controller_version": 3})  # no trial
        store.close()
    assert main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split() == ["campaign", "trials", "first", "second", "won", "lost", "p"]
    assert lines[1:] == [f"{camp:42s}      6      3      5    3    1  0.62"]  # p = 2 x 5/16


class _Still:
    """A stand-in policy: stay put."""

    needs_truth = False

    def initial_state(self):
        return None

    def choose(self, obs, memory, rng):
        return np.zeros(3), memory


def test_the_gripper_command_ramps_shut_at_the_close_speed():
    """The close is a ramp from the pre-shape at close_speed_m_s (a step slams the fingers in at up
    to 0.7 m/s and shoves an object 1-2 cm off the centre line out of the jaw); the command is read
    at every plant step, so it moves between the controller's 0.1 s updates."""
    from dataclasses import replace

    import drake_grasp.visuomotor.controller as vm

    def controller(speed):
        ctrl = vm.VisuomotorController(_Still(), np.array([0.5, 0.1, 0.0, 0.3]), ControllerConfig(close_speed_m_s=speed))
        return ctrl, ctrl.CreateDefaultContext()

    closing = vm.ControllerState(phase=vm.Phase.CLOSE, gripper=0.0, close_from=0.03, close_start=1.0)

    def command(ctrl, ctx, state, t):
        ctx.get_mutable_abstract_state(0).set_value(state)
        ctx.SetTime(t)
        return float(ctrl.GetOutputPort("gripper_position").Eval(ctx)[0])

    ctrl, ctx = controller(0.075)
    assert command(ctrl, ctx, closing, 1.0) == pytest.approx(0.03)
    assert command(ctrl, ctx, closing, 1.2) == pytest.approx(0.03 - 0.075 * 0.2)
    assert command(ctrl, ctx, closing, 1.6) == 0.0  # shut, and stays there
    assert command(ctrl, ctx, replace(closing, phase=vm.Phase.LIFT, phase_start=1.8), 1.9) == 0.0
    assert command(ctrl, ctx, replace(closing, phase=vm.Phase.DESCEND, gripper=0.03), 1.2) == pytest.approx(0.03)
    ctrl, ctx = controller(0.0)
    assert command(ctrl, ctx, closing, 1.0) == 0.0  # a step


def test_the_controllers_state_lives_in_its_context():
    """Two contexts of one controller run apart: the phase machine, the policy's memory and the
    random streams are the Context's (a fresh context starts over and repeats the first)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.sensors import ImageDepth32F

    import drake_grasp.visuomotor.controller as vm
    from drake_grasp.visuomotor.config import MotionNoise

    hand = np.array([0.0, 0.0, 0.0, 0.3])
    model = _TwoGrasps(hand, [0.03, 0.0, 0.0], [-0.03, 0.0, 0.0])
    ctrl = vm.VisuomotorController(NetworkPolicy(model), hand, iterations=20, motion_noise=MotionNoise(), seed=3)

    def run(t):
        ctx = ctrl.CreateDefaultContext()
        img = ImageDepth32F(64, 64)
        img.mutable_data[:] = 0.4
        ctrl.get_input_port(0).FixValue(ctx, img)
        Simulator(ctrl, ctx).AdvanceTo(t)
        return ctx

    a, b = run(0.45), run(0.45)
    sa, sb = ctrl.status(a), ctrl.status(b)
    assert sa.iteration == 5 and np.array_equal(sa.executed, sb.executed)
    assert not np.allclose(sa.executed, sa.believed)  # the motion noise drew
    memory = a.get_abstract_state(1).get_value()
    assert memory.pose is not None and np.array_equal(memory.pose, b.get_abstract_state(1).get_value().pose)
    fresh = ctrl.CreateDefaultContext()
    assert ctrl.status(fresh).iteration == 0 and fresh.get_abstract_state(1).get_value().pose is None
    assert (a.get_abstract_state(ctrl.stream_index).get_value()
            != fresh.get_abstract_state(ctrl.stream_index).get_value())


@pytest.mark.slow
def test_a_fresh_context_of_the_same_diagram_gives_the_same_trial():
    """The trial is the diagram and its Context: run again from a new context of the same diagram
    (clutter-moving: the push draws from the stream in the Context), it gives the same record."""
    from drake_grasp.visuomotor.trial import build_visuomotor_diagram, simulate_trial

    spec = visuomotor_specs("clutter-moving", "gpd", 2, motion_noise=True)[1]
    system = build_visuomotor_diagram(spec)
    first = simulate_trial(system).record.to_dict()
    again = simulate_trial(system, system.new_context()).record.to_dict()
    for d in (first, again):
        d.pop("wall_s"), d.pop("sim_wall_s")
    assert first["moved"] is not None and first["failure"] != "not_finished"
    assert again == first


def test_preshape_opens_past_the_object_under_the_tcp_not_to_its_neighbour():
    """The adaptive pre-shape: the extent along the closing axis of what stands under the TCP, plus
    the clearance; a neighbour past a gap does not widen it; nothing under the TCP: fully open."""
    from drake_grasp.visuomotor.controller import preshape_half_open
    from drake_grasp.core.pointcloud import HALF_OPEN

    def block(u0, u1, top, step=0.002):  # points on a block's top, along the closing axis (world y at θ = π/2)
        u, t = np.meshgrid(np.arange(u0, u1 + 1e-9, step), np.arange(-0.015, 0.015 + 1e-9, step))
        return np.column_stack([-t.ravel(), u.ravel(), np.full(u.size, top)])

    pose = np.array([0.0, 0.0, math.pi / 2])  # closing axis = world y
    obj = block(-0.02, 0.02, 0.04)  # 4 cm wide, 4 cm tall
    q = preshape_half_open(obj, pose, tcp_z=0.02, clear=0.008)
    assert q == pytest.approx(0.028, abs=0.0025)
    neighbour = block(0.032, 0.06, 0.05)  # 12 mm past the object's edge
    assert preshape_half_open(np.vstack([obj, neighbour]), pose, tcp_z=0.02) == pytest.approx(q)
    # a lower neighbour the fingertips stay above does not count either, a touching one does
    low = block(0.022, 0.06, 0.003)
    assert preshape_half_open(np.vstack([obj, low]), pose, tcp_z=0.02) == pytest.approx(q)
    touching = block(0.022, 0.03, 0.04)
    assert preshape_half_open(np.vstack([obj, touching]), pose, tcp_z=0.02) > q + 0.008
    # across the axis the fingers do not reach: a block beside the slab is ignored
    beside = block(-0.02, 0.06, 0.04) + [0.05, 0.0, 0.0]
    assert preshape_half_open(np.vstack([obj, beside]), pose, tcp_z=0.02) == pytest.approx(q)
    assert preshape_half_open(neighbour, pose, tcp_z=0.02) == HALF_OPEN  # nothing under the TCP
    assert preshape_half_open(block(-0.06, 0.06, 0.04), pose, tcp_z=0.02) == HALF_OPEN  # wider: clipped
    assert preshape_half_open(np.zeros((0, 3)), pose, tcp_z=0.02) == HALF_OPEN


def test_campaign_config_is_the_serialised_config_and_the_versions(tmp_path):
    """A campaign's identity is its config (every controller, policy and noise field), its trial 0
    seed and the code versions: a campaign run with another close speed or pre-shape is not the
    stored one (resuming across is refused by the config check)."""
    from drake_grasp.core.store import ResultsStore, StoreError
    from drake_grasp.visuomotor.config import VisuomotorConfig, config_of_identity, load_config
    from drake_grasp.visuomotor.cost import METRIC_VERSION
    from drake_grasp.visuomotor.trial import campaign_config

    specs = visuomotor_specs("single", "gpd", 1)
    config = campaign_config(specs)
    assert config["controller"]["preshape"] == "adaptive" and config["controller"]["close_speed_m_s"] == 0.075
    assert config["versions"] == {"controller": 3, "policy": 3, "scene": 2, "metric": METRIC_VERSION}
    assert config["trial0_seed"] == specs[0].seed and config["policy"] == PolicyConfig().__dict__
    slow = load_config(data="controller: {close_speed_m_s: 0.04, preshape: open}")
    other = campaign_config(visuomotor_specs("single", "gpd", 1, config=slow))
    assert other["controller"]["close_speed_m_s"] == 0.04 and other["controller"]["preshape"] == "open"
    assert {k for k in config if config[k] != other[k]} == {"controller"}
    # the identity gives the config back
    back = config_of_identity(other)
    assert back.controller == slow.controller and back.method == "gpd" and back == VisuomotorConfig(
        scenario="single", method="gpd", controller=slow.controller)
    store = ResultsStore(tmp_path / "results.sqlite")
    store.register("visuomotor/single/gpd/clean", config)
    with pytest.raises(StoreError, match="another configuration"):
        store.register("visuomotor/single/gpd/clean", other)
    store.close()


def test_failure_kinds_read_from_the_records():
    from drake_grasp.visuomotor.trial import failure_kind, summarise

    lift = lambda *rises: {f"o{i}": {"rise_m": r, "fingers_touching": 1} for i, r in enumerate(rises)}  # noqa: E731
    recs = [{"success": True, "lifts": lift(0.1)},
            {"success": False, "failure": "error: RuntimeError: NaN"},
            {"success": False, "lifts": lift(0.1, 0.1), "gripper_q": 0.01},
            {"success": False, "lifts": lift(0.1, 0.0), "gripper_q": 0.01},
            {"success": False, "lifts": lift(0.0, 0.0), "gripper_q": 0.0},
            {"success": False, "lifts": lift(0.01), "gripper_q": 0.02},
            # closed on something 4 cm wide, shut fully during the lift: it slipped out
            {"success": False, "lifts": lift(0.0, 0.0), "gripper_q": 0.0, "gripper_q_closed": 0.02},
            {"success": False, "lifts": lift(0.0, 0.0), "gripper_q": 0.0, "gripper_q_closed": 0.0}]
    assert [failure_kind(r) for r in recs] == [None, "error", "two lifted", "not held", "closed on nothing",
                                               "not lifted", "dropped", "closed on nothing"]
    assert summarise(recs)["failure_kinds"] == {"error": 1, "two lifted": 1, "not held": 1,
                                                 "closed on nothing": 2, "not lifted": 1, "dropped": 1}


def test_a_diverged_contact_solve_is_run_again_at_a_finer_step_and_only_that(tmp_path):
    from drake_grasp.visuomotor import trial as E
    from drake_grasp.core.store import ResultsStore, run_stored_campaign

    spec = visuomotor_specs("single", "gpd", 1, seed=2)[0]
    nan = RuntimeError("The Hessian of the momentum cost along the search direction is NaN.")
    calls = []

    def flaky(errors):
        def run(s, time_step):
            calls.append(time_step)
            if errors:
                raise errors.pop(0)
            return {"key": s.key, "success": True, "time_step": time_step}
        return run

    rec = E.run_trial_record(spec, flaky([nan]))
    assert calls == [None, E.RETRY_TIME_STEP] and rec["success"] and rec["time_step"] == E.RETRY_TIME_STEP
    assert rec["physics_retry"]["time_step"] == E.RETRY_TIME_STEP and "NaN" in rec["physics_retry"]["first_error"]
    calls.clear()  # a bug is not retried: it stays an error, visible
    rec = E.run_trial_record(spec, flaky([ValueError("bad offset shape")]))
    assert calls == [None] and rec["failure"].startswith("error: ValueError") and "physics_retry" not in rec
    calls.clear()  # diverged twice: an error that says it was retried
    rec = E.run_trial_record(spec, flaky([nan, RuntimeError("SceneGraph encountered a non-finite value")]))
    assert calls == [None, E.RETRY_TIME_STEP] and rec["failure"].startswith("error: RuntimeError: SceneGraph")
    assert "NaN" in rec["physics_retry"]["first_error"]
    assert not E.is_divergence(E.SceneLeftTable("NaN-free scene left the table"))
    assert not E.is_divergence(ValueError("NaN in an offset"))
    # SAP's own words for a diverged solve are retried too, as the hold tests retry them
    assert E.is_divergence(RuntimeError("SapSolver: the solver failed to converge in 100 iterations"))
    from drake_grasp.core.errors import WeightsError

    assert not E.is_divergence(WeightsError("model.pt: NaN weights"))
    assert E.summarise([rec, {"success": True, "physics_retry": {"time_step": 0.005}}])["physics_retries"] == 2

    # the finer step reaches the plant
    system = E.build_visuomotor_diagram(spec, time_step=E.RETRY_TIME_STEP)
    assert system.station.plant.time_step() == E.RETRY_TIME_STEP

    # --retry-errors reruns the stored error trials, and only them
    specs = [VisuomotorSpec("single", "gpd", t, t) for t in range(3)]
    outcome = {0: "ok", 1: "error", 2: "ok"}

    ran = []

    def fn(s):
        ran.append(s.trial)
        return {"trial": s.trial}, {"key": s.key, "failure": None if outcome[s.trial] == "ok" else "error: x"}

    run_stored_campaign(tmp_path, "c", {}, specs, fn, workers=0, progress=False)
    assert ran == [0, 1, 2]
    store = ResultsStore(tmp_path / "results.sqlite")
    assert store.error_keys("c") == {specs[1].key}
    store.close()
    outcome[1] = "ok"
    ran.clear()
    run_stored_campaign(tmp_path, "c", {}, specs, fn, workers=0, resume=True, progress=False)
    assert ran == []  # a plain resume keeps what is stored
    recs = run_stored_campaign(tmp_path, "c", {}, specs, fn, workers=0, resume=True, progress=False, retry_errors=True)
    assert ran == [1] and [r["failure"] for r in recs] == [None, None, None]


def test_a_campaign_of_the_same_config_is_reused_from_another_folder_and_only_then(tmp_path):
    from drake_grasp.core.store import ResultsStore, StoreError, run_stored_campaign

    specs = [VisuomotorSpec("single", "gpd", t, t) for t in range(3)]
    ran = []

    def fn(s):
        ran.append(s.trial)
        return {"trial": s.trial}, {"key": s.key, "success": s.trial != 1, "where": str(len(ran))}

    src, same, other = tmp_path / "src", tmp_path / "same", tmp_path / "other"
    run_stored_campaign(src, "c", {"net": None}, specs[:2], fn, workers=0, progress=False)
    assert ran == [0, 1]
    ran.clear()
    # the same config: the stored trials are copied as they were, only the missing one runs
    recs = run_stored_campaign(same, "c", {"net": None}, specs, fn, workers=0, progress=False, reuse=[src])
    assert ran == [2] and [r["success"] for r in recs] == [True, False, True]
    assert [r["where"] for r in recs[:2]] == ["1", "2"]
    store = ResultsStore(same / "results.sqlite")
    assert store.config("c") == {"net": None} and len(store.rows("c")) == 3
    store.close()
    ran.clear()  # another config (other weights, another code version): nothing is reused
    run_stored_campaign(other, "c", {"net": "w"}, specs, fn, workers=0, progress=False, reuse=[src])
    assert ran == [0, 1, 2]
    with pytest.raises(StoreError, match="no results database"):
        run_stored_campaign(tmp_path / "x", "c", {}, specs, fn, workers=0, progress=False, reuse=[tmp_path / "missing"])


def test_a_replay_finds_the_weights_that_drove_a_stored_campaign_by_their_sha256(tmp_path):
    from drake_grasp.visuomotor import trial as E
    from drake_grasp.core.store import ResultsStore
    from drake_grasp.core.paths import DEFAULT_COSTTOGO, DEFAULT_VISUOMOTOR_NETWORKS

    store = ResultsStore(tmp_path / "results.sqlite")
    pair = E.visuomotor_specs("clutter", "ctr", 2)
    store.register("pair", E.campaign_config(pair, pair[0].weights))
    one = E.visuomotor_specs("clutter", "ctr", 2, weights=DEFAULT_COSTTOGO)
    store.register("one", E.campaign_config(one, one[0].weights))
    store.register("gpd", E.campaign_config(E.visuomotor_specs("clutter", "gpd", 2)))
    store.register("lost", {"network": {"weights_sha256": ["0123456789abcdef"]}})
    store.close()
    assert E.stored_campaign_weights(tmp_path, "pair") == [str(p) for p in DEFAULT_VISUOMOTOR_NETWORKS]
    assert E.stored_campaign_weights(tmp_path, "one") == [str(DEFAULT_COSTTOGO)]
    assert E.stored_campaign_weights(tmp_path, "gpd") is None
    with pytest.raises(ValueError, match="0123456789abcdef"):
        E.stored_campaign_weights(tmp_path, "lost")
    with pytest.raises(ValueError, match="no campaign 'ctr'"):
        E.stored_campaign_weights(tmp_path, "ctr")
    with pytest.raises(ValueError, match="no results database"):
        E.stored_campaign_weights(tmp_path / "elsewhere", "pair")
