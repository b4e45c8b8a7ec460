"""Shared fixtures: small scenarios built in code, so tests stay independent of files."""

import pytest

from drake_grasp.core.scenario import scenario_for_object


@pytest.fixture
def cube_scenario():
    s = scenario_for_object("cube")
    s.camera.enabled = False
    return s
