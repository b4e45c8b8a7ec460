"""core.holds: a grasp executed in the gripper-only scene is judged by the physics."""

import math

import pytest

from drake_grasp.core.holds import HoldScene, HoldTest
from drake_grasp.core.objects import get_object

DOWN = (0.0, 0.0, -1.0)


@pytest.fixture(scope="module")
def sphere():
    return HoldScene(get_object("sphere"))


def test_a_centred_grasp_holds_through_the_lift_and_the_sweep(sphere):
    r = sphere.run((0, 0, 0), (1, 0, 0), DOWN, 0.06)
    assert r.held and r.slip_m < 0.001 and r.opening_m > 0.03


def test_a_grasp_off_the_sphere_s_diameter_squeezes_it_out_and_it_falls(sphere):
    r = sphere.run((0, 0.02, 0), (1, 0, 0), DOWN, 0.06)
    assert not r.held and r.opening_m < 0.002


def test_jaws_that_close_on_nothing_let_the_object_fall_under_its_weight(sphere):
    # the TCP 10 cm beside the sphere: nothing in the jaws; with its weight off the sphere would
    # stay where it floats (slip = the 10 cm lift); it falls metres in the test's 4 s
    r = sphere.run((0, 0.10, 0), (1, 0, 0), DOWN, 0.06)
    assert not r.held and r.slip_m > 1.0


def test_a_flat_faced_grasp_off_centre_still_holds():
    r = HoldScene(get_object("cube"), HoldTest(sweep_s=1.2)).run((0, 0.01, 0), (1, 0, 0), DOWN, 0.06)
    assert r.held, r


def test_many_grasps_are_labelled_in_parallel_and_cached(tmp_path):
    import numpy as np

    from drake_grasp.core.holds import hold_labels

    model = get_object("sphere")
    center = np.array([[0, 0, 0], [0, 0.02, 0], [0, 0, 0.005], [0, 0.10, 0]], float)
    axis = np.array([[1, 0, 0]] * 4, float)
    test = HoldTest(sweep_s=1.2)
    one = hold_labels(model, center, axis, DOWN, 0.06, test=test, cache_dir=tmp_path)
    assert one["held"].tolist() == [True, False, True, False]
    assert len(list(tmp_path.glob("holds_*.npz"))) == 1
    two = hold_labels(model, center, axis, DOWN, 0.06, test=test, workers=2)  # a pool, no cache
    assert np.array_equal(one["held"], two["held"]) and np.allclose(one["slip_m"], two["slip_m"])
    # the cached file answers the same call; another test is another file
    assert np.array_equal(hold_labels(model, center, axis, DOWN, 0.06, test=test, cache_dir=tmp_path)["slip_m"], one["slip_m"])
    hold_labels(model, center[:1], axis[:1], DOWN, 0.06, test=HoldTest(sweep_s=0.8), cache_dir=tmp_path)
    assert len(list(tmp_path.glob("holds_*.npz"))) == 2


def test_an_interrupted_hold_labels_call_keeps_its_grasps_and_the_same_call_runs_only_the_rest(tmp_path, monkeypatch):
    """Ctrl-C on the third chunk: Interrupted names what is kept, the two chunks that ran stay beside
    the labels file (not as one), the same call again executes only the others and returns what an
    uninterrupted call does. Verdicts that differ grasp by grasp stand in for the physics."""
    import numpy as np

    from drake_grasp.core import holds
    from drake_grasp.core.store import Interrupted

    runs, stop = [], {"at": 2 * holds.CHUNK}

    def fake_job(job):
        _tag, start, _model, center = job[:4]
        if start == stop["at"]:
            raise KeyboardInterrupt
        runs.append(len(center))
        return 0, start, center[:, 0] > 0, center[:, 1].copy()

    monkeypatch.setattr(holds, "_run_job", fake_job)
    model = get_object("cube")
    rng = np.random.default_rng(0)
    n = 5 * holds.CHUNK + 3
    center, axis = rng.normal(size=(n, 3)) * 0.01, np.tile([1.0, 0, 0], (n, 1))
    with pytest.raises(Interrupted, match=f"{2 * holds.CHUNK} of {n} grasps of cube executed, kept beside"):
        holds.hold_labels(model, center, axis, DOWN, 0.06, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.partial"))) == 1 and not list(tmp_path.glob("holds_*.npz"))
    runs.clear()
    stop["at"] = None
    out = holds.hold_labels(model, center, axis, DOWN, 0.06, cache_dir=tmp_path)
    assert sum(runs) == n - 2 * holds.CHUNK
    assert not list(tmp_path.glob("*.partial")) and len(list(tmp_path.glob("holds_*.npz"))) == 1
    assert out["held"].tolist() == (center[:, 0] > 0).tolist() and np.array_equal(out["slip_m"], center[:, 1])
    assert 0 < out["held"].sum() < n
    runs.clear()
    again = holds.hold_labels(model, center, axis, DOWN, 0.06, cache_dir=tmp_path)  # read back, nothing run
    assert not runs and np.array_equal(again["slip_m"], out["slip_m"])


# ---- hold tables: built once per object x approach, read by the visuomotor labels ---------------
def _write_table(cache_dir, model, grasps, approach, held, test=None):
    """A table as build_tables writes it, with chosen verdicts (the physics is tested above)."""
    import numpy as np

    from drake_grasp.core.holds import table_path

    path = table_path(cache_dir, model, grasps, approach, test)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, held=np.asarray(held, bool), slip_m=np.zeros(len(held)))
    return path


def test_one_table_serves_every_yaw_and_position_of_an_orientation():
    import math

    import numpy as np

    from drake_grasp.core.holds import approach_in_object
    from drake_grasp.core.scene import orientations, resting_pose

    model = get_object("cylinder")
    rests = orientations("cylinder@1", model)
    ds = {approach_in_object(resting_pose(model, rpy, yaw, (x, 0.1))[:3, :3]).tobytes()
          for rpy in rests for yaw in np.linspace(-math.pi, math.pi, 7) for x in (0.0, 0.3)}
    assert len(ds) == 2  # standing, and lying (lying_rotated differs by a yaw only)
    assert orientations("box_1", model) and orientations("cube@1", get_object("cube")) == [
        r.rpy for r in get_object("cube").rest_poses]


def test_tables_are_built_for_candidates_only_read_back_and_a_missing_one_is_named(tmp_path):
    import numpy as np

    from drake_grasp.core.antipodal import AntipodalGrasps
    from drake_grasp.core.holds import MissingHoldTable, build_tables, hold_mask

    model = get_object("sphere")
    # a diameter grasp, one off the diameter, one whose closing axis is the approach (no candidate)
    g = AntipodalGrasps(np.array([[0, 0, 0], [0, 0.02, 0], [0, 0, 0]], float),
                        np.array([[1, 0, 0], [1, 0, 0], [0, 0, 1]], float), np.full(3, 0.06))
    down = np.array([0.0, 0.0, -1.0])
    with pytest.raises(MissingHoldTable, match="no hold table for sphere"):
        hold_mask(model, g, down, tmp_path)
    calls = []
    summary = build_tables([(model, g, down)], tmp_path, HoldTest(), progress=lambda d, t: calls.append((d, t)))
    assert summary[0]["candidates"] == 2 and summary[0]["held"] == 1 and summary[0]["built"]
    assert calls[-1] == (2, 2)
    assert hold_mask(model, g, down, tmp_path).tolist() == [True, False, False]
    again = build_tables([(model, g, down)], tmp_path, HoldTest())  # nothing left to run
    assert not again[0]["built"] and again[0]["held"] == 1


def test_a_sharing_table_executes_one_grasp_of_each_near_group_and_gives_the_others_its_label(tmp_path):
    import numpy as np

    from drake_grasp.core.antipodal import AntipodalGrasps
    from drake_grasp.core.holds import build_tables, hold_mask, share_groups, table_path

    model = get_object("sphere")
    # two groups 1 mm / 3 degrees apart within each: on the diameter (holds) and 2 cm off it (falls)
    t = math.radians(3.0)
    center = np.array([[0, 0, 0], [0.001, 0, 0], [0, 0.02, 0], [0, 0.021, 0]], float)
    axis = np.array([[1, 0, 0], [math.cos(t), math.sin(t), 0], [1, 0, 0], [-1, 0, 0]], float)
    g = AntipodalGrasps(center, axis, np.full(4, 0.06))
    rep = share_groups(center, axis, 0.002, 5.0)
    assert rep[0] == rep[1] and rep[2] == rep[3] and rep[0] != rep[2]
    assert len(set(share_groups(center, axis, 0.0005, 5.0).tolist())) == 4  # nothing that near: all run
    down = np.array([0.0, 0.0, -1.0])
    shared = HoldTest(share_radius_m=0.002, share_angle_deg=5.0)
    assert "share_radius_m" not in HoldTest().as_config()  # the tables built before sharing keep their names
    assert table_path(tmp_path, model, g, down, shared) != table_path(tmp_path, model, g, down, HoldTest())
    calls = []
    summary = build_tables([(model, g, down)], tmp_path, shared, progress=lambda d, n: calls.append((d, n)))
    assert calls[-1] == (2, 2)  # two executions for four grasps
    assert summary[0]["candidates"] == 4 and summary[0]["tested"] == 2 and summary[0]["held"] == 2
    assert hold_mask(model, g, down, tmp_path, shared).tolist() == [True, True, False, False]
    with np.load(table_path(tmp_path, model, g, down, shared)) as z:
        assert z["tested"].sum() == 2 and z["tested"][rep[0]] and z["tested"][rep[2]]
        assert z["slip_m"][0] == z["slip_m"][1]


def test_hold_checked_labels_use_only_the_grasps_that_held_and_relabel_both_ways(tmp_path, capsys):
    """A collection generated with --holds labels from the held grasps only (here a table in which
    none held: every label is the no-grasp cost); --relabel --holds turns a plain collection's labels
    into those, and --relabel without it gives back exactly the plain labels."""
    import json

    import numpy as np

    from drake_grasp.cli.app import main
    from drake_grasp.core.scene import given_pool
    from drake_grasp.visuomotor.cost import NO_GRASP_COST, true_grasps
    from drake_grasp.visuomotor.holdtruth import HoldChecked, hold_table_items
    from drake_grasp.visuomotor.dataset import generate

    holds = tmp_path / "holds"
    out = tmp_path / "vm"
    # the tables must be there before anything is written
    assert main(["dataset", "visuomotor", "--out", str(out), "--images", "128", "--objects", "cube",
                 "--holds", str(holds), "--workers", "1"]) == 2
    assert "--holds" in capsys.readouterr().err and not out.exists()
    with pytest.raises(ValueError, match="no such folder"):  # nor through the API
        generate(out, 128, seed=2, workers=1, progress=False, objects=("cube",), holds_dir=holds)
    assert not out.exists()
    items = hold_table_items(given_pool(["cube"]), height="executed")  # the tables --holds reads by default
    assert len(items) == 1  # the cube's three rest poses differ by a yaw
    _, model, grasps, d = items[0]
    from drake_grasp.core.holds import candidates

    n = len(candidates(grasps, d))
    half = np.arange(n) % 2 == 0
    _write_table(holds, model, grasps, d, half)
    # the mask keeps exactly the held candidates
    from drake_grasp.core.scene import resting_pose

    X = resting_pose(model, model.rest_poses[0].rpy, 0.4, (0.45, 0.0))
    every, checked = true_grasps([(model, X)]), true_grasps([(model, X)], holds=HoldChecked(holds, height="executed"))
    assert 0 < len(checked) < len(every)
    assert {tuple(p) for p in checked.poses} <= {tuple(p) for p in every.poses}

    plain = tmp_path / "plain"
    generate(plain, 128, seed=2, workers=1, progress=False, objects=("cube",))
    _write_table(holds, model, grasps, d, np.zeros(n, bool))  # now none held
    assert main(["dataset", "visuomotor", "--out", str(out), "--images", "128", "--seed", "2", "--objects", "cube",
                 "--holds", str(holds), "--workers", "1"]) == 0
    meta = json.loads((out / "collection.json").read_text())
    assert meta["holds"]["dir"] == str(holds) and meta["holds"]["height"] == "executed"
    assert meta["command"].endswith(f"--holds {holds} --hold-height executed")
    z = np.load(out / "chunk_00000.npz")
    assert bool(z["hold_checked"]) and np.allclose(z["cost"], NO_GRASP_COST)
    # relabelling keeps the images and offsets (drawn near every true grasp) and changes the labels
    fresh = dict(np.load(plain / "chunk_00000.npz"))
    assert "hold_checked" not in fresh
    assert main(["dataset", "visuomotor", "--relabel", "--out", str(plain), "--holds", str(holds), "--workers", "1"]) == 0
    z = np.load(plain / "chunk_00000.npz")
    assert np.array_equal(z["depth"], fresh["depth"]) and np.allclose(z["cost"], NO_GRASP_COST) and z["hold_checked"]
    assert json.loads((plain / "collection.json").read_text())["command"].endswith(f"--holds {holds} --hold-height executed")
    assert main(["dataset", "visuomotor", "--relabel", "--out", str(plain), "--workers", "1"]) == 0
    z = np.load(plain / "chunk_00000.npz")
    assert np.allclose(z["cost"], fresh["cost"], atol=1e-7) and "hold_checked" not in z.files
    assert "holds" not in json.loads((plain / "collection.json").read_text())
    capsys.readouterr()
    assert main(["dataset", "visuomotor", "--on-policy", "--out", str(tmp_path / "op"), "--holds", str(holds)]) == 2
    assert "--holds: for offline data" in capsys.readouterr().err


def test_holds_build_names_a_bad_object_in_one_line_and_creates_nothing(tmp_path, capsys):
    from drake_grasp.cli.app import main

    out = tmp_path / "holds"
    assert main(["holds", "build", "visuomotor", "--out", str(out), "--objects", "no_such_thing"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --objects no_such_thing") and err.count("\n") == 1 and not out.exists()


def test_a_diverged_solve_is_retried_at_a_finer_step_and_else_labelled_not_held():
    import math

    from drake_grasp.core.holds import HoldResult, run_guarded

    class Diverges:
        def run(self, *a):
            raise RuntimeError("The SAP solver failed to converge at simulation time = 0.86.")

    class Holds:
        def run(self, *a):
            return HoldResult(True, 0.001, 0.05)

    class Bug:
        def run(self, *a):
            raise RuntimeError("index out of range")

    model, args = get_object("sphere"), ((0, 0, 0), (1, 0, 0), DOWN, 0.06)
    assert run_guarded({"main": Diverges(), "retry": Holds()}, model, HoldTest(), *args).held
    r = run_guarded({"main": Diverges(), "retry": Diverges()}, model, HoldTest(), *args)
    assert not r.held and math.isnan(r.slip_m)
    with pytest.raises(RuntimeError, match="index out of range"):  # a bug is not an outcome
        run_guarded({"main": Bug()}, model, HoldTest(), *args)


def test_a_settled_pose_a_few_degrees_off_uses_its_orientation_s_table_and_far_off_is_named(tmp_path):
    import math

    import numpy as np

    from drake_grasp.core.holds import MissingHoldTable, candidates
    from drake_grasp.core.scene import given_pool, resting_pose
    from drake_grasp.visuomotor.holdtruth import HoldChecked, hold_table_items

    (_, model, grasps, d), = hold_table_items(given_pool(["cube"]))
    _write_table(tmp_path, model, grasps, d, np.ones(len(candidates(grasps, d)), bool))
    X = resting_pose(model, model.rest_poses[0].rpy, 0.3, (0.4, 0.1))

    def tilted(deg):
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        T = np.eye(4)
        T[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
        return T @ X

    h = HoldChecked(tmp_path)
    assert h.mask(model, tilted(3.0)).sum() == len(candidates(grasps, d))
    with pytest.raises(MissingHoldTable, match="more than 5 degrees"):
        h.mask(model, tilted(10.0))


def test_executed_grasps_close_where_the_trial_s_grasp_motion_does():
    """At the controller's height: grasp_depth_m below the highest surface under the TCP (a cube's
    top face), at least min_tcp_z_m above the table; the same axes and order, jaws fully open."""
    import numpy as np

    from drake_grasp.core.antipodal import MAX_WIDTH, AntipodalGrasps, object_mesh
    from drake_grasp.visuomotor.config import ControllerConfig
    from drake_grasp.visuomotor.holdtruth import executed_grasps

    cube = get_object("cube")
    V, _, _ = object_mesh(cube)
    g = AntipodalGrasps(np.array([[0.0, 0.0, -0.01], [0.005, 0.0, 0.0]]), np.array([[1.0, 0, 0], [0, 1.0, 0]]),
                        np.full(2, 0.05))
    e = executed_grasps(cube, g, (0.0, 0.0, -1.0))
    c = ControllerConfig()
    top, table = V[:, 2].max(), V[:, 2].min()
    assert np.allclose(e.center[:, 2], max(top - c.grasp_depth_m, table + c.min_tcp_z_m), atol=1e-9)
    assert np.allclose(e.center[:, :2], g.center[:, :2]) and np.array_equal(e.axis, g.axis)
    assert np.all(e.width == MAX_WIDTH)
    # approached from the side (the cube's +y face up): the same rule in that orientation
    side = executed_grasps(cube, g, (0.0, -1.0, 0.0))
    assert np.allclose(side.center[:, 1], max(V[:, 1].max() - c.grasp_depth_m, V[:, 1].min() + c.min_tcp_z_m))


def test_downward_rays_skip_the_triangles_they_cannot_meet_and_give_the_same_numbers():
    """core.holds._down_hits leaves out triangles whose (x, y) box misses the rays' before the exact
    test: the distances are bit for bit those of testing every triangle (the tables' names hash the
    grasps it places), misses included."""
    import numpy as np

    from drake_grasp.core.antipodal import _ray_hits, object_mesh
    from drake_grasp.core.holds import _down_hits

    V, F, _ = object_mesh(get_object("banana"))
    tri = V[F]
    lo, hi = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
    rng, met = np.random.default_rng(3), []
    for _ in range(20):
        xy = rng.uniform(V[:, :2].min(axis=0) - 0.02, V[:, :2].max(axis=0) + 0.02) + rng.normal(0, 0.01, (15, 2))
        origins = np.column_stack([xy, np.full(15, V[:, 2].max() + 0.01)])
        full = _ray_hits(origins, np.tile(DOWN, (15, 1)), tri).min(axis=1)
        assert np.array_equal(_down_hits(origins, tri, lo, hi), full)
        met += list(np.isfinite(full))
    assert 0 < sum(met) < len(met)  # rays that met the banana and rays that missed it


def test_an_interrupted_build_keeps_its_finished_tables_and_lists_them(tmp_path, monkeypatch, capsys):
    """Ctrl-C (or SIGTERM) mid-build: the tables finished so far stay, tables.json lists exactly
    those, the command line says how many are there in one line (exit 130), and the same command
    then builds only the rest. The physics is replaced by fixed verdicts here (tested above)."""
    import json

    import numpy as np

    from drake_grasp.cli.app import main
    from drake_grasp.core import holds

    runs = []

    def fake_job(job, stop_at=1):
        tag, start, _model, center = job[:4]
        if tag == stop_at:
            raise KeyboardInterrupt
        runs.append(tag)
        return tag, start, np.ones(len(center), bool), np.zeros(len(center))

    monkeypatch.setattr(holds, "_run_job", fake_job)
    out = tmp_path / "holds"
    cmd = ["holds", "build", "visuomotor", "--out", str(out), "--objects", "cube", "--workers", "1"]
    assert main(cmd) == 130
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"interrupted: 1 of 3 hold tables are in {out} (1 built now)"), err
    index = json.loads((out / "tables.json").read_text())
    assert [t["key"] for t in index["tables"]] == ["cube@0.85"] and index["tables"][0]["height"] == "executed"
    assert {t["file"] for t in index["tables"]} == {p.name for p in out.glob("holds_*.npz")}
    runs.clear()
    monkeypatch.setattr(holds, "_run_job", lambda job: fake_job(job, stop_at=None))
    assert main(cmd) == 0 and set(runs) == {1, 2}  # table 0 is not run again
    index = json.loads((out / "tables.json").read_text())
    assert sorted(t["key"] for t in index["tables"]) == ["cube@0.85", "cube@1", "cube@1.15"]


def test_grconvnet_tables_test_its_own_grasp_sets_where_the_niryo_pick_closes(tmp_path, monkeypatch):
    """`holds build grconvnet`: GR-ConvNet's grasp sets (3000 samples per object, as its dataset
    labels from), each grasp moved to where the Niryo pick's vertical approach closes: on a
    standing cube, GRASP_DEPTH below its top face, the jaws opened 2 cm wider than the grasp.
    Their tables sit beside the visuomotor ones in one folder, each entry naming its system."""
    import inspect
    import json

    import numpy as np

    from drake_grasp.cli import holds as cli_holds
    from drake_grasp.cli.app import main
    from drake_grasp.core import holds
    from drake_grasp.core.holds import candidates
    from drake_grasp.core.scene import given_pool, resting_pose, surface_points
    from drake_grasp.niryo import holds as niryo_holds
    from drake_grasp.niryo.detector import GRASP_DEPTH
    from drake_grasp.visuomotor.cost import object_grasps

    assert cli_holds.SAMPLES == {"grconvnet": niryo_holds.GT_SURFACE_SAMPLES,
                                 "visuomotor": inspect.signature(object_grasps).parameters["n_samples"].default}
    pool = given_pool(["cube"])
    items = niryo_holds.hold_table_items(pool)
    assert len(items) == 1  # the cube's rest poses differ by a yaw
    key, model, tested, d = items[0]
    g = niryo_holds.grasp_set(key, model)
    assert len(g) == len(tested) and np.array_equal(g.axis, tested.axis)
    idx = candidates(tested, d)
    top = float((surface_points(model) @ resting_pose(model, model.rest_poses[0].rpy, 0.0, (0, 0))[:3, :3].T)[:, 2].max())
    assert len(idx) > 100 and np.allclose(tested.center[idx, 2], top - GRASP_DEPTH, atol=1e-6)
    assert np.allclose(tested.width, g.width + 0.02)

    def fake_job(job):
        tag, start, _model, center = job[:4]
        return tag, start, np.arange(start, start + len(center)) % 3 > 0, np.zeros(len(center))

    monkeypatch.setattr(holds, "_run_job", fake_job)
    out = tmp_path / "holds"
    assert main(["holds", "build", "grconvnet", "--out", str(out), "--objects", "cube", "--workers", "1"]) == 0
    assert main(["holds", "build", "visuomotor", "--out", str(out), "--objects", "cube", "--workers", "1"]) == 0
    index = json.loads((out / "tables.json").read_text())["tables"]
    by = {(t["system"], t["key"]): t for t in index}
    assert len(index) == 6 and len({t["file"] for t in index}) == 6
    assert by[("grconvnet", "cube@1")]["n_samples"] == 3000 and by[("visuomotor", "cube@1")]["n_samples"] == 400
    assert by[("grconvnet", "cube@1")]["candidates"] > 2 * by[("visuomotor", "cube@1")]["candidates"]
    test = niryo_holds.grconvnet_test()
    assert holds.hold_mask(model, tested, d, out, test).sum() == by[("grconvnet", "cube@1")]["held"]
    # near-duplicates shared executions: fewer ran than there are candidates, and the index says how many
    g1 = by[("grconvnet", "cube@1")]
    assert 0 < g1["tested"] < g1["candidates"] / 4 and g1["share_radius_m"] == 0.002
    assert "tested" not in by[("visuomotor", "cube@1")] and "share_radius_m" not in json.loads(
        (out / "tables.json").read_text())["test"]


def test_grconvnet_tables_grasps_are_the_same_numbers_found_on_two_workers():
    """`holds build grconvnet` and `dataset grconvnet --holds` find where the pick closes on every
    grasp before any table is read (the tables are keyed by those grasps): shared out object by
    object, the grasps and their order are bit for bit the serial ones, and progress counts objects."""
    import numpy as np

    from drake_grasp.core.scene import given_pool
    from drake_grasp.niryo import holds as niryo_holds

    pool = given_pool(["cube", "sphere"])
    serial = niryo_holds.hold_table_items(pool)
    niryo_holds._TESTED.clear()
    seen = []
    shared = niryo_holds.hold_table_items(pool, workers=2, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 2), (2, 2)]
    assert [(k, m.name) for k, m, _g, _d in shared] == [(k, m.name) for k, m, _g, _d in serial] and len(serial) >= 2
    for (_, _, g1, d1), (_, _, g2, d2) in zip(serial, shared):
        assert np.array_equal(d1, d2)
        for f in ("center", "axis", "width"):
            assert np.array_equal(getattr(g1, f), getattr(g2, f))
    assert len(niryo_holds._TESTED) == len(serial)  # the caller's cache holds what the workers found


def test_grconvnet_labels_with_holds_leave_out_the_downward_grasps_that_did_not_hold(tmp_path, capsys):
    """`dataset grconvnet --holds DIR`: the tables must be there first (one line, nothing made);
    with a table in which no downward candidate held, every rectangle of such a grasp is gone and
    only the ray-only ones stay; dataset.json records the tables and the command; `--relabel
    --holds` gives exactly those labels, and `--relabel` alone gives back the plain ones."""
    import json

    import numpy as np

    from drake_grasp.cli.app import main
    from drake_grasp.core.holds import candidates
    from drake_grasp.core.scene import CATALOGUE_SCALES, object_pools
    from drake_grasp.niryo import holds as nh
    from drake_grasp.niryo.dataset import data_command, find_samples

    holds, out, plain = tmp_path / "holds", tmp_path / "checked", tmp_path / "plain"
    cmd = ["dataset", "grconvnet", "--scenes", "6", "--seed", "3", "--objects", "cube", "--workers", "1"]
    assert main(cmd + ["--out", str(out), "--holds", str(holds)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --holds {holds}: no such folder") and "holds build grconvnet" in err
    assert err.rstrip().endswith("--objects cube")
    assert err.count("\n") == 1 and not out.exists()
    seen, unseen = object_pools(CATALOGUE_SCALES, ("cube",))
    for _key, model, g, d in nh.hold_table_items({**seen, **unseen}):
        _write_table(holds, model, g, d, np.zeros(len(candidates(g, d)), bool), nh.grconvnet_test())

    def positives(folder):
        return {s.name: s.pos_path.read_text() for s in find_samples(folder)}

    assert main(cmd + ["--out", str(plain)]) == 0
    assert main(cmd + ["--out", str(out), "--holds", str(holds)]) == 0
    a, b = positives(plain), positives(out)
    n = {k: v.count("\n") for k, v in a.items()}
    m = {k: v.count("\n") for k, v in b.items()}
    assert a.keys() == b.keys() and all(m[k] <= n[k] for k in n) and sum(m.values()) < sum(n.values()) / 2
    info = json.loads((out / "dataset.json").read_text())
    assert info["holds"]["dir"] == str(holds) and info["holds"]["tables"] == 1
    assert data_command(out).endswith(f"--holds {holds}")
    assert main(cmd + ["--out", str(out)]) == 2  # resuming without the tables it began with is refused
    assert "holds" in capsys.readouterr().err
    assert main(["dataset", "grconvnet", "--relabel", "--out", str(plain), "--seed", "3", "--holds", str(holds),
                 "--workers", "1"]) == 0
    assert positives(plain) == b and json.loads((plain / "dataset.json").read_text())["holds"] == info["holds"]
    assert main(["dataset", "grconvnet", "--relabel", "--out", str(plain), "--seed", "3", "--workers", "1"]) == 0
    assert positives(plain) == a and "holds" not in json.loads((plain / "dataset.json").read_text())


def test_stops_reports_a_scene_object_by_object_where_one_settled_off_its_tables():
    """analysis.stops: an object with no table in its settled pose counts as unknown, not as a reason to drop
    the scene's other objects' holds (before, one such object voided the whole scene)."""
    import numpy as np

    from drake_grasp.core.holds import MissingHoldTable
    from drake_grasp.visuomotor.analysis.stops import _TabledOnly
    from drake_grasp.visuomotor.cost import object_grasps, true_grasps

    cube, sphere = get_object("cube"), get_object("sphere")

    class Checked:  # the cube has a table that says every grasp held; the sphere has none
        n_samples = 400

        def mask(self, model, X_WO):
            if model.name == "sphere":
                raise MissingHoldTable("sphere: no table")
            return np.ones(len(object_grasps(model, 400)), dtype=bool)

    X_cube, X_sphere = np.eye(4), np.eye(4)
    X_cube[:3, 3] = [0.0, 0.0, 0.025]
    X_sphere[:3, 3] = [0.2, 0.0, 0.03]
    scene = [(cube, X_cube), (sphere, X_sphere)]
    tabled = _TabledOnly(Checked())
    held = true_grasps(scene, holds=tabled)
    every = true_grasps(scene)
    assert tabled.untabled == {"sphere"}
    assert len(held) == len(every.of_object(0)) > 0 and set(held.object_index) == {0}
    with pytest.raises(MissingHoldTable):  # the plain check still refuses the scene as a whole
        true_grasps(scene, holds=Checked())


def test_pool_entries_gives_exactly_the_keys_asked_for_and_names_every_unknown_one():
    from drake_grasp.core.scene import object_pools, pool_entries

    got = pool_entries(["drill@1.15", "box_00", "cube@1"])
    assert list(got) == ["drill@1.15", "box_00", "cube@1"]
    seen, _unseen = object_pools((0.85, 1.0, 1.15))
    assert got["drill@1.15"] is not None and got["box_00"].name == seen["box_00"].name
    with pytest.raises(ValueError, match=r"not in the pool: cube@2 drill \("):
        pool_entries(["cube@2", "cube@1", "drill"])


def test_an_interrupted_table_keeps_its_executed_grasps_and_the_rerun_runs_only_the_others(tmp_path, monkeypatch, capsys):
    """Ctrl-C in the middle of a table: the grasps it executed stay beside the folder's tables (not
    as a table), the line says so, the rerun executes only the grasps that had not run, and the
    finished table is the one an uninterrupted build writes. Fixed verdicts that differ grasp by
    grasp stand in for the physics (tested above)."""
    import numpy as np

    from drake_grasp.cli.app import main
    from drake_grasp.core import holds

    runs = []

    def fake_job(job, stop=None):
        tag, start, _model, center = job[:4]
        if (tag, start) == stop:
            raise KeyboardInterrupt
        runs.append((tag, len(center)))
        return tag, start, center[:, 0] > 0, center[:, 1].copy()

    def build(out, stop=None):
        monkeypatch.setattr(holds, "_run_job", lambda job: fake_job(job, stop))
        return main(["holds", "build", "visuomotor", "--out", str(out), "--objects", "cube", "--workers", "1"])

    whole = tmp_path / "whole"
    assert build(whole) == 0
    sizes = {}
    for tag, n in runs:
        sizes[tag] = sizes.get(tag, 0) + n
    assert sizes[1] > 2 * holds.CHUNK  # table 1 stops after two of its jobs
    out = tmp_path / "stopped"
    runs.clear()
    assert build(out, stop=(1, 2 * holds.CHUNK)) == 130
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"1 built now, and {2 * holds.CHUNK} executed grasps of 1 unfinished tables beside them" in err, err
    parts = list(out.glob("*.partial"))
    assert len(parts) == 1 and len(list(out.glob("holds_*.npz"))) == 1
    runs.clear()
    assert build(out) == 0
    assert sum(n for tag, n in runs if tag == 1) == sizes[1] - 2 * holds.CHUNK and 0 not in {t for t, _ in runs}
    assert not list(out.glob("*.partial"))
    tables = sorted(p.name for p in whole.glob("holds_*.npz"))
    assert tables == sorted(p.name for p in out.glob("holds_*.npz"))
    held = []
    for name in tables:
        with np.load(whole / name) as a, np.load(out / name) as b:
            assert np.array_equal(a["held"], b["held"]) and np.array_equal(a["slip_m"], b["slip_m"])
            held += list(a["held"])
    assert 0 < sum(held) < len(held)  # the verdicts differ grasp by grasp, so a misplaced one would show
