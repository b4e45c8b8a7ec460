"""The generated models: current with their generator, loadable, and true to the Niryo kinematics."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from drake_grasp.core import assets, objects
from drake_grasp.core.station import add_arm, make_arm_control_plant, make_parser, SDF_DIR


def test_committed_sdf_matches_generator():
    assert assets.stale_files() == [], "run `python -m drake_grasp.core.assets` and commit sdf/"


@pytest.mark.parametrize("rel", ["parallel_jaw_gripper.sdf", "table.sdf", "workspace.sdf", "marker/aruco_plate_0.sdf", "marker/aruco_plate_1.sdf"]
                         + [f"objects/{n}.sdf" for n in objects.CATALOGUE])
def test_every_model_parses(rel):
    plant = MultibodyPlant(0.001)
    make_parser(plant).AddModels(str(SDF_DIR / rel))
    plant.Finalize()
    assert plant.num_bodies() > 1


def test_niryo_forward_kinematics_matches_published_urdf():
    plant = MultibodyPlant(0.0)
    arm = add_arm(plant)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    X = plant.GetFrameByName("tool_link", arm).CalcPoseInWorld(ctx)
    # REFERENCE_FACTS: at q = 0 tool_link is at (0.2452, 0, 0.4175), tool x the approach axis.
    np.testing.assert_allclose(X.translation(), [0.2452, 0.0, 0.4175], atol=5e-4)
    np.testing.assert_allclose(X.rotation().matrix()[:, 0], [1, 0, 0], atol=1e-4)
    assert plant.num_actuators() == 6
    lower = plant.GetPositionLowerLimits()
    upper = plant.GetPositionUpperLimits()
    np.testing.assert_allclose(upper[5], 2.57436, atol=1e-5)
    np.testing.assert_allclose(lower[1], -1.5708, atol=1e-5)
    np.testing.assert_allclose(plant.GetVelocityUpperLimits(), [2.2, 2.0, 2.0, 2.0, 2.5, 3.14])


def test_control_plant_tcp_is_below_the_flange_when_looking_down():
    plant = make_arm_control_plant()
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, [0, 0, 0, 0, -np.pi / 2, 0])
    X_tool = plant.GetFrameByName("tool_link").CalcPoseInWorld(ctx)
    X_tcp = plant.GetFrameByName("tcp").CalcPoseInWorld(ctx)
    np.testing.assert_allclose(X_tool.translation() - X_tcp.translation(), [0, 0, assets.GRIPPER_TCP_Z], atol=1e-6)
    np.testing.assert_allclose(X_tcp.rotation().matrix()[:, 2], [0, 0, -1], atol=1e-6)


def test_objects_are_pla_and_fit_the_gripper():
    for model in objects.CATALOGUE.values():
        assert 0.02 < model.mass() < 0.4, model.name
        assert model.mu == objects.PLA_MU
        for site in model.grasp_sites:
            assert site.width < 2 * assets.GRIPPER_MAX_Q - 0.01, model.name
    assert 2 * assets.GRIPPER_MAX_Q >= 0.06


def test_meshes_have_normals_and_full_texture_coordinates():
    for name in ("objects/banana.obj", "objects/drill.obj", "marker/aruco_plate_0.obj"):
        text = (SDF_DIR / name).read_text().splitlines()
        nv = sum(1 for l in text if l.startswith("v "))
        assert nv == sum(1 for l in text if l.startswith("vn ")) == sum(1 for l in text if l.startswith("vt "))
        assert nv > 8
