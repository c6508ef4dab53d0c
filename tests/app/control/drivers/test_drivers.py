import pytest

from app.control.drivers import DriverConfig, make_driver
from app.settings import Settings


@pytest.mark.parametrize("plant, deficit_pa", [("paper-sim", 90e3), ("rig-like", 150e3)])
def test_the_plant_preset_reaches_the_simulator_driver(plant, deficit_pa):
    driver = make_driver("sim", DriverConfig(dt=1e-3, rest_angle_rad=0.2, plant=plant))
    assert driver.rig.params.low_pressure_deficit_pa == deficit_pa


def test_pamlab_sim_plant_is_read_and_checked(monkeypatch):
    from pydantic import ValidationError

    monkeypatch.setenv("PAMLAB_SIM_PLANT", "rig-like")
    assert Settings().sim_plant == "rig-like"
    monkeypatch.setenv("PAMLAB_SIM_PLANT", "rig")
    with pytest.raises(ValidationError):
        Settings()
