"""The station builder: both cells build from their YAML with the documented ports; a bad cell
field is a one-line error naming it; the YAML agrees with the constants the systems use."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from drake_grasp.core import assets
from drake_grasp.core.cell import CellError, load_cell
from drake_grasp.core.scenario import CameraConfig, Scenario, load_scenario, scenario_for_object
from drake_grasp.core.station import (
    NIRYO_CELL_YAML,
    X_GRIPPER_CAMERA,
    X_TOOL_GRIPPER,
    make_station,
    niryo_cell,
)
from drake_grasp.visuomotor.station import CELL_YAML, VISUOMOTOR_CAMERA, make_ur5e_station, visuomotor_scenario

INPUTS = {"arm.position", "gripper.position"}
OUTPUTS = {"arm.state", "gripper.state", "tcp.pose", "body_poses", "contact_results", "query_object", "plant.state",
           "camera.rgb_image", "camera.depth_image", "camera.label_image"}


def port_names(diagram):
    return ({diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())},
            {diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())})


def test_niryo_cell_builds_with_the_documented_ports():
    station = make_station(scenario_for_object("cube", 0))
    assert port_names(station.diagram) == (INPUTS, OUTPUTS)
    assert station.camera.get_name() == "wrist_camera"
    assert station.diagram.GetOutputPort("arm.state").size() == 12
    assert set(station.objects) == {"cube"} and station.finger_bodies()[0].name() == "left_finger"


def test_niryo_cell_without_camera_has_no_camera_ports():
    s = scenario_for_object("cube", 0)
    s.camera.enabled = False
    station = make_station(s)
    assert station.camera is None
    assert port_names(station.diagram) == (INPUTS, {p for p in OUTPUTS if not p.startswith("camera.")})


def test_ur5e_cell_builds_with_the_documented_ports():
    station = make_ur5e_station([], visuomotor_scenario(depth_noise=False))
    assert port_names(station.diagram) == (INPUTS, OUTPUTS)
    assert station.plant.GetModelInstanceName(station.arm) == "ur5e"
    assert station.plant.time_step() == 0.01


def test_cells_agree_with_the_systems_constants():
    niryo = niryo_cell()
    weld = next(d.add_weld for d in niryo.directives if d.add_weld is not None)
    assert weld.X_PC.GetDeterministicValue().IsExactlyEqualTo(X_TOOL_GRIPPER)
    assert niryo.camera.X_PB.GetDeterministicValue().IsExactlyEqualTo(X_GRIPPER_CAMERA)
    assert X_GRIPPER_CAMERA.IsExactlyEqualTo(RigidTransform(RollPitchYaw(assets.WRIST_CAMERA_RPY), assets.WRIST_CAMERA_XYZ))
    # a default Scenario's plant and camera are the Niryo cell's
    s = Scenario()
    assert CameraConfig.from_drake(niryo.camera) == s.camera == CameraConfig()
    assert repr(niryo.plant_config) == repr(s.plant)
    # the visuomotor camera: 64 px over a 60 degree field of view
    assert VISUOMOTOR_CAMERA.fx == VISUOMOTOR_CAMERA.fy == 64 / 2 / math.tan(math.radians(30.0))
    assert load_cell(CELL_YAML).camera.width == 64


def write(tmp_path, text):
    p = tmp_path / "cell.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("old, new, field", [
    ("  gripper_kd: 20.0\n", "  gripper_kd: 20.0\n  colour: red\n", "colour"),
    ("  time_step: 0.01\n", "  time_step: fast\n", "plant_config"),
    ("  arm: niryo_one\n", "  arm: niryo_two\n", "robot.arm"),
    ("  z_far: 3.0\n", "  z_far: 3.0\n  fx: 600\n", "fx"),
    ("    base_frame: parallel_jaw_gripper::base\n", "", "camera.X_PB.base_frame"),
])
def test_bad_cell_field_is_a_one_line_error_naming_it(tmp_path, old, new, field):
    text = NIRYO_CELL_YAML.read_text()
    assert old in text
    p = write(tmp_path, text.replace(old, new))
    with pytest.raises(CellError) as err:
        load_cell(p)
    msg = str(err.value)
    assert str(p) in msg and field in msg and "\n" not in msg, msg


def test_cell_yaml_errors_name_the_file(tmp_path):
    with pytest.raises(CellError, match="cannot read"):
        load_cell(tmp_path / "nope.yaml")
    with pytest.raises(CellError, match="line"):
        load_cell(write(tmp_path, "robot:\n  arm: [a\n"))


def test_scenario_plant_is_drakes_config_with_the_old_field_names(tmp_path):
    p = tmp_path / "scene.yaml"
    p.write_text("plant: {time_step: 0.005, discrete_contact_approximation: sap}\n")
    s = load_scenario(p)
    assert (s.plant.time_step, s.plant.discrete_contact_approximation, s.plant.contact_model) == \
        (0.005, "sap", "hydroelastic_with_fallback")
    p.write_text("plant: {penetration_allowance: 0.002}\n")  # a Drake field a scenario can now set
    assert load_scenario(p).plant.penetration_allowance == 0.002 and load_scenario(p).plant.time_step == 0.01
    assert np.isclose(make_station(scenario_for_object("cube", 0, plant=s.plant)).plant.time_step(), 0.005)


def test_drakes_half_space_note_is_dropped_and_other_drake_warnings_pass():
    """The floor's "no deformable contact for rigid half spaces" note is filtered from the "drake"
    logger (every worker process of a protocol printed it); any other Drake message passes."""
    import logging

    from drake_grasp.core.cell import HALF_SPACE_NOTE

    def record(msg):
        return logging.LogRecord("drake", logging.WARNING, "", 0, msg, None, None)

    assert HALF_SPACE_NOTE in logging.getLogger("drake").filters
    assert not HALF_SPACE_NOTE.filter(record("Rigid (non-deformable) half spaces are not currently supported for "
                                             "deformable contact; registration is allowed, but no contact data "
                                             "will be reported."))
    assert HALF_SPACE_NOTE.filter(record("another Drake warning"))
