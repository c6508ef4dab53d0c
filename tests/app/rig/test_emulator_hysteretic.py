"""The emulator runs the `hysteretic` plant (`pamlab rig-emulator --plant hysteretic`, docs/model.md §2.4)."""

import math

import pytest

from app.cli import build_parser
from app.rig.device import PayloadStep
from app.rig.emulator import PLANTS, Emulator, EmulatorConfig
from pamcore.plant import hysteretic_plant


def _rest_angles(plant: str) -> tuple[float, float]:
    """The emulated arm (valve at its closed centre: no controller) at 60 deg with 23 kg; 7 kg put on at
    2 s and taken off at 6 s: the angle [deg] at 2 s and at 12 s."""
    config = EmulatorConfig(
        port=0,
        http_port=None,
        plant=plant,
        payload_kg=23.0,
        payload_changes=[PayloadStep(2.0, 30.0, 0.0), PayloadStep(6.0, 23.0, 0.0)],
        rest_angle_deg=60.0,
    )
    emulator = Emulator(config)
    try:
        device = emulator.device
        angles = []
        for until_s in (2.0, 12.0):
            while device.steps * device.dt < until_s:
                device.step(device.steps * device.dt)
            angles.append(math.degrees(device.rig.theta))
        return angles[0], angles[1]
    finally:
        emulator.server.close()


def test_the_emulator_holds_the_offset_its_hysteretic_plant_remembers():
    assert "hysteretic" in PLANTS and PLANTS["hysteretic"]() == hysteretic_plant()
    args = build_parser().parse_args(["rig-emulator", "--plant", "hysteretic", "--port", "0"])
    assert args.plant == "hysteretic"
    before, after = _rest_angles("hysteretic")
    assert before == pytest.approx(60.0, abs=1e-6)
    assert after - before < -0.5  # it came back up contracting, on the weaker branch, and stays low
    blend_before, blend_after = _rest_angles("paper-sim")
    assert abs(blend_after - blend_before) < 0.1
