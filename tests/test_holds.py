"""core.holds: a grasp executed in the gripper-only scene is judged by the physics."""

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
