import math

import numpy as np
import pytest

from app.view3d import ArmView, pressure_colour
from tests.app.conftest import free_port


@pytest.fixture(scope="module")
def view():
    v = ArmView("127.0.0.1", free_port(), lambda: None)
    yield v
    v.stop()


def test_forearm_follows_the_measured_angle_and_the_ghost_the_desired(view):
    view.show(math.radians(90), math.radians(60), 4e5, 23.0)
    assert np.allclose(view.forearm.position, (0.25, 0.0, 0.0), atol=1e-9)
    assert np.allclose(view.ghost.position, (0.25 * math.sin(math.radians(60)), 0, -0.25 * math.cos(math.radians(60))))
    assert view.ghost.visible and view.payload.visible
    tip = np.array(view.payload.position)
    assert tip[0] == pytest.approx(0.5)


def test_muscles_shorten_and_swell_with_the_joint_angle(view):
    view.show(0.0, math.nan, 1e5, 0.0)
    rest = np.array(view.muscles[0].scale)
    assert not view.ghost.visible and not view.payload.visible
    view.show(math.radians(100), math.nan, 6e5, 0.0)
    flexed = np.array(view.muscles[0].scale)
    assert rest[2] == pytest.approx(0.40) and flexed[2] == pytest.approx(0.40 * (1 - 0.174), abs=0.002)
    assert flexed[0] == pytest.approx(0.01993, abs=1e-4) and rest[0] == pytest.approx(0.0127)


def test_payload_is_sized_by_mass(view):
    view.show(math.radians(45), math.nan, 3e5, 5.0)
    small = view.payload.scale
    view.show(math.radians(45), math.nan, 3e5, 45.0)
    assert np.all(np.array(view.payload.scale) > np.array(small))


def test_pressure_colour_runs_blue_to_red():
    assert pressure_colour(0.0) == (40, 90, 255)
    assert pressure_colour(0.83e6) == (255, 90, 40)
    assert pressure_colour(2e6) == pressure_colour(0.83e6)
