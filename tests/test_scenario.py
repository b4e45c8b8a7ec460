"""Scenario loading: valid YAML, and bad YAML that names the file and the field."""

import numpy as np
import pytest

from drake_grasp.core.scenario import ScenarioError, load_scenario, resolve_placements, scenario_for_object, in_workspace


def write(tmp_path, text):
    p = tmp_path / "scene.yaml"
    p.write_text(text)
    return p


def test_valid_scenario_loads(tmp_path):
    p = write(tmp_path, "objects:\n  - name: cube\n    xy: [0.27, 0.01]\n    yaw_deg: 10\n  - name: sphere\nseed: 3\n")
    s = load_scenario(p)
    assert [o.name for o in s.objects] == ["cube", "sphere"]
    assert s.objects[0].xy == [0.27, 0.01] and s.objects[1].xy is None
    placements = resolve_placements(s)
    assert placements[0].xyz[:2] == (0.27, 0.01)
    assert in_workspace(s.workspace, placements[1].xyz[:2])
    # seeded: the same seed gives the same random placement
    assert resolve_placements(load_scenario(p))[1] == placements[1]


@pytest.mark.parametrize(
    "text, field",
    [
        ("objects:\n  - name: teapot\n", "objects[0].name"),
        ("objects:\n  - pose: lying\n", "objects[0].name"),
        ("objects:\n  - name: cube\n    xy: [0.9, 0.0]\n", "objects[0].xy"),
        ("objects:\n  - name: cylinder\n    pose: upside_down\n", "objects[0].pose"),
        ("objects:\n  - name: cube\n    colour: red\n", "colour"),
        ("plant:\n  time_step: -1\n", "plant.time_step"),
        ("plant:\n  time_step: fast\n", "plant"),
        ("plant:\n  time_stepp: 0.01\n", "time_stepp"),
        ("camera:\n  fx: wide\n", "camera"),
    ],
)
def test_bad_scenario_names_file_and_field(tmp_path, text, field):
    p = write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert str(p) in msg and field in msg, msg


def test_malformed_yaml_names_file_and_line(tmp_path):
    p = write(tmp_path, "objects:\n  - name: cube\n   xy: [0.2, 0\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    assert str(p) in str(err.value) and "line" in str(err.value)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.yaml")


def test_pose_jitter_is_seeded_and_small():
    a = scenario_for_object("cube", 0, seed=5, jitter_m=0.003, jitter_deg=3.0).objects[0]
    b = scenario_for_object("cube", 0, seed=5, jitter_m=0.003, jitter_deg=3.0).objects[0]
    c = scenario_for_object("cube", 0, seed=6, jitter_m=0.003, jitter_deg=3.0).objects[0]
    assert a == b and a != c
    centre = np.array([0.26, 0.0])
    assert np.all(np.abs(np.array(a.xy) - centre) <= 0.003)
    assert abs(a.yaw_deg) <= 3.0
