import math

import pytest

from app.control.drivers import make_driver


def test_sim_plant_preset_reaches_the_simulator_driver(monkeypatch):
    monkeypatch.delenv("PAMLAB_SIM_PLANT", raising=False)
    assert make_driver("sim", dt=1e-3, rest_angle_rad=0.2).rig.params.low_pressure_deficit_pa == 90e3
    monkeypatch.setenv("PAMLAB_SIM_PLANT", "rig-like")
    assert make_driver("sim", dt=1e-3, rest_angle_rad=0.2).rig.params.low_pressure_deficit_pa == 150e3
    # an explicit plant wins over the environment
    driver = make_driver("sim", dt=1e-3, rest_angle_rad=math.radians(10), plant="paper-sim")
    assert driver.rig.params.low_pressure_deficit_pa == 90e3


def test_an_unknown_sim_plant_is_refused(monkeypatch):
    from pydantic import ValidationError

    monkeypatch.setenv("PAMLAB_SIM_PLANT", "rig")
    with pytest.raises(ValidationError):
        make_driver("sim", dt=1e-3, rest_angle_rad=0.2)
