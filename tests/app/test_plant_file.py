"""Plant files on the command line, in the emulator and in the service's simulator (app/plant_file.py)."""

import json
import math

import pytest
from pydantic import ValidationError

from app.cli import main
from app.control.drivers import DriverConfig
from app.control.drivers.sim import _make
from app.plant_file import PlantFileError, load_plant_file, parse_plant_overrides
from app.rig.emulator import Emulator, EmulatorConfig
from app.settings import Settings

SHORT = ["--rest-s", "0.5", "--lift-s", "3", "--hold-s", "1", "--return-s", "3", "--final-rest-s", "0.5"]


def _file(tmp_path, text, name="plant.json"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _simulate(capsys, *extra):
    main(["simulate", "--controller", "ff+pid", "--payload-kg", "23", *SHORT, "--json", *extra])
    return json.loads(capsys.readouterr().out)


def test_simulate_runs_the_preset_with_the_file_overrides(capsys, tmp_path):
    plain = _simulate(capsys)
    path = _file(tmp_path, json.dumps({"muscle_force_scale": 0.7, "valve": {"discharge_coefficient": 0.5}}))
    changed = _simulate(capsys, "--plant-file", str(path))
    assert changed["plant_file"] == str(path) and changed["plant"] == "paper-sim"
    # a weaker muscle and a slower valve follow worse
    assert changed["rms_error_deg"] > plain["rms_error_deg"] + 0.05
    same = _simulate(capsys, "--plant-file", str(_file(tmp_path, "{}", "empty.json")))
    assert same["rms_error_deg"] == plain["rms_error_deg"] and same["phases"] == plain["phases"]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('{"valve": {"discharge_coeficient": 0.7}}', "--plant-file: valve.discharge_coeficient: is not a parameter"),
        ('{"friction_scale": 9}', "--plant-file: friction_scale: 9.0 is outside [0.5, 2.0]"),
        ('{"friction_scale": NaN}', "--plant-file: plant_file: not valid JSON: NaN"),
        ("[1, 2]", "--plant-file: plant_file: must be a JSON object"),
        ("{", "--plant-file: plant_file: not valid JSON"),
    ],
)
def test_bad_plant_files_exit_2_with_the_field(capsys, tmp_path, text, needle):
    path = _file(tmp_path, text)
    for command in (
        ["simulate", "--controller", "ff+pid", "--payload-kg", "23", *SHORT],
        ["rig-emulator", "--port", "0", "--http-port", "0"],
    ):
        with pytest.raises(SystemExit) as exit_:
            main([*command, "--plant-file", str(path)])
        assert exit_.value.code == 2
        assert needle in capsys.readouterr().err


def test_a_missing_plant_file_exits_2(capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", "--controller", "pid", "--payload-kg", "0", *SHORT, "--plant-file", str(tmp_path / "no")])
    assert exit_.value.code == 2
    assert "--plant-file: plant_file: cannot read" in capsys.readouterr().err


def test_parse_refuses_infinity():
    with pytest.raises(PlantFileError) as caught:
        parse_plant_overrides('{"valve": {"max_area_m2": Infinity}}')
    assert caught.value.field == "plant_file"


def test_the_emulator_runs_the_overridden_plant(tmp_path):
    plant, overrides = load_plant_file("rig-like", _file(tmp_path, '{"arm": {"coulomb_nm": 4.0}}'))
    emulator = Emulator(EmulatorConfig(port=0, http_port=None, plant="rig-like", plant_overrides=overrides))
    try:
        assert emulator.device.rig.params == plant
        assert emulator.device.rig.params.arm.coulomb_nm == 4.0
        assert emulator.device.rig.params.low_pressure_deficit_pa == 150e3
    finally:
        emulator.server.close()


def test_the_service_simulator_takes_the_file_and_a_bad_one_stops_the_settings(tmp_path, monkeypatch):
    from app.wiring import loop_config

    path = _file(tmp_path, '{"inertia_scale": 1.4, "muscle": {"rubber_modulus_pa": 2e6}}')
    monkeypatch.setenv("PAMLAB_SIM_PLANT_FILE", str(path))
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'db.sqlite'}")
    config = loop_config(settings)
    assert config.driver_options["sim_plant_overrides"] == {"inertia_scale": 1.4, "muscle": {"rubber_modulus_pa": 2e6}}
    driver = _make(DriverConfig(dt=1e-3, rest_angle_rad=math.radians(10), options=config.driver_options))
    try:
        assert driver.rig.params.inertia_scale == 1.4 and driver.rig.params.muscle.rubber_modulus_pa == 2e6
    finally:
        driver.close()
    path.write_text('{"muscle": {"rubber_modulus": 2e6}}')
    with pytest.raises(ValidationError, match=r"sim_plant_file: muscle\.rubber_modulus: is not a parameter"):
        Settings()


def test_serve_stops_on_a_bad_plant_file(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("PAMLAB_SIM_PLANT_FILE", str(_file(tmp_path, '{"valve_delay_s": 1.0}')))
    with pytest.raises(SystemExit) as exit_:
        main(["serve", "--database-url", f"sqlite:///{tmp_path / 'db.sqlite'}", "--port", "1"])
    assert exit_.value.code == 2
    assert "sim_plant_file: valve_delay_s: 1.0 is outside [0.0, 0.1] s" in capsys.readouterr().err
