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
