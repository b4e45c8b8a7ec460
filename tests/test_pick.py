"""Whole picks in the physics simulation, judged by the outcome monitor."""

import json
import subprocess
import sys

import pytest
from pydrake.math import RigidTransform

from drake_grasp.niryo.pick import build_pick_diagram, run_pick
from drake_grasp.niryo.geometric import grasp_from_geometry
from drake_grasp.core.objects import get_object
from drake_grasp.core.scenario import scenario_for_object


def pick(name, pose=0, seed=0, **kw):
    s = scenario_for_object(name, pose, seed, jitter_m=0.003, jitter_deg=3.0)
    s.camera.enabled = False
    return run_pick(name, scenario=s, **kw)


@pytest.mark.parametrize("name", ["cube", "cylinder", "sphere"])
def test_ground_truth_pick_succeeds_and_completes(name):
    r = pick(name)
    assert r.success and r.completed and r.failure is None, r
    assert r.final_phase == "done"
    assert r.lift_height_m > 0.09
    assert r.slip_mm < 2.0


@pytest.mark.slow
@pytest.mark.parametrize("name, pose", [("banana", 0), ("drill", 0), ("drill", 1), ("cylinder", 1)])
def test_other_objects_and_poses(name, pose):
    r = pick(name, pose)
    assert r.success and r.completed, r


def test_closing_on_air_is_a_failure_not_a_success():
    s = scenario_for_object("cube")
    s.camera.enabled = False
    placement_xy = s.objects[0].xy
    X_WO = RigidTransform([placement_xy[0], placement_xy[1], 0.025])
    g = grasp_from_geometry(get_object("cube"), X_WO)
    # the same grasp, 8 cm to the side of the cube: the jaws close on nothing
    g_air = type(g)(RigidTransform(g.X_WG.rotation(), g.X_WG.translation() + [0.0, 0.08, 0.0]), g.width)
    r = run_pick("cube", scenario=s, grasp=g_air)
    assert not r.success and not r.completed
    assert r.failure == "close"
    assert r.final_phase == "lift"  # the trial stops at the first failed check


def test_cli_pick_json_last_line():
    out = subprocess.run(
        [sys.executable, "-m", "drake_grasp.cli.app", "pick", "--object", "cube", "--json"],
        capture_output=True, text=True, timeout=300, check=True,
    )
    record = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("object", "success", "completed", "failure", "sim_time_s", "wall_time_s"):
        assert key in record
    assert record["object"] == "cube" and record["success"] and record["completed"]
    assert record["failure"] is None and record["sim_time_s"] > 10


def test_cli_bad_scenario_reports_file_and_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects:\n  - name: cube\n    xy: [0.5, 0.3]\n")
    out = subprocess.run(
        [sys.executable, "-m", "drake_grasp.cli.app", "pick", "--scenario", str(bad), "--json"],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 2
    assert str(bad) in out.stderr and "objects[0].xy" in out.stderr


def test_unknown_target_is_a_clear_error():
    s = scenario_for_object("cube")
    s.camera.enabled = False
    with pytest.raises(ValueError, match="not in the scenario"):
        build_pick_diagram(s, target="drill")
