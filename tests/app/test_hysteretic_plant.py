"""The service's simulated rig runs the `hysteretic` preset (PAMLAB_SIM_PLANT=hysteretic, docs/model.md §2.4)."""

import typing

from app.control.drivers import DriverConfig, make_driver
from app.settings import Settings
from pamcore.plant import PLANT_PRESETS


def test_every_plant_preset_is_a_sim_plant_setting():
    allowed = typing.get_args(Settings.model_fields["sim_plant"].annotation)
    assert sorted(allowed) == sorted(PLANT_PRESETS)


def test_pamlab_sim_plant_hysteretic_reaches_the_simulator_driver(monkeypatch):
    monkeypatch.setenv("PAMLAB_SIM_PLANT", "hysteretic")
    plant = Settings().sim_plant
    driver = make_driver("sim", DriverConfig(dt=1e-3, rest_angle_rad=0.2, plant=plant))
    assert driver.rig.params.has_memory and driver.rig.params.hysteresis_travel_m == 0.004
