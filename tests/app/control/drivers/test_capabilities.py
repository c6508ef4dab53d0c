"""A driver is treated by what its Capabilities declare, never by its class: the loop, the control process
and the settings read them (app/control/drivers/__init__.py)."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from pathlib import Path

import pytest

from app.control.drivers import CAPABILITIES, Capabilities, RateRefused, Sample, driver_capabilities
from app.control.drivers.sim import SimulatorDriver
from app.control.proc.loop import ControlLoop
from app.control.proc.process import LoopConfig
from app.control.shared import commands as c
from app.control.shared.ring import INDEX
from app.control.web.client import ControlClient, ControlUnavailable
from app.settings import Settings
from pamcore.payload_estimate import EstimatorParams
from pamcore.trajectory import lift_hold_return
from tests.support.loop import DT, LoopHarness

SHORT = lift_hold_return(rest_s=0.2, lift_s=0.5, hold_s=0.2, return_s=0.5, final_rest_s=0.2)
RECORDING = "tests.app.control.recording_driver"


class LoadCellRig(SimulatorDriver):
    """A real rig with a load cell, stood in for by the simulated plant: it has the simulator's methods (so
    a type check would take it for one) but declares a real rig: no payload the service may set, its
    samples weigh the arm."""

    name = "load-cell"

    def __init__(self, capabilities: Capabilities, weighed_kg: float = 17.0) -> None:
        super().__init__(dt=DT, rest_angle_rad=math.radians(10.0), seed=3)
        self.capabilities = capabilities
        self.weighed_kg = weighed_kg
        self.attached: list[float] = []

    def read(self, deadline_s: float) -> Sample:
        s = super().read(deadline_s)
        return Sample(s.theta, s.pressure_gauge, s.counter, s.device_time_s, self.weighed_kg)

    def attach_payload(self, payload_kg: float) -> None:
        self.attached.append(payload_kg)
        super().attach_payload(payload_kg)


REAL = Capabilities(max_rate_hz=1000.0, default_rate_hz=1000.0, sample_counter=True)


def test_a_real_rig_with_a_load_cell_is_not_taken_for_the_simulator():
    rig = LoadCellRig(REAL)
    h = LoopHarness(rig)
    h.step(5)
    h.step(commands=[c.SimPayload(30.0, 0.5, "op")])
    refused = h.ack()
    assert not refused.ok and refused.code == "state" and "simulated rig only" in (refused.error or "")
    row = h.step(commands=[c.StartRun(1, SHORT, "ff+pid", {}, 23.0, "op")])
    assert h.ack().ok
    assert rig.attached == []  # nobody is strapped into a real rig by the service
    assert row[INDEX["payload_kg"]] == pytest.approx(17.0)  # what the load cell weighs
    # not calibrated as a simulated plant: the estimator's uncalibrated balance
    assert h.loop.estimator_params == EstimatorParams()


def test_the_same_rig_declaring_a_simulated_payload_gets_one():
    rig = LoadCellRig(dataclasses.replace(REAL, simulated=True, simulated_payload=True))
    h = LoopHarness(rig)
    h.step(5)
    h.step(commands=[c.StartRun(1, SHORT, "ff+pid", {}, 23.0, "op")])
    assert h.ack().ok and rig.attached == [23.0]
    h.step(commands=[c.SimPayload(30.0, 0.5, "op")])
    assert h.ack().ok


@pytest.mark.parametrize("counter, stale", [(True, False), (False, True)])
def test_a_repeated_sample_is_known_by_the_counter_only_where_the_driver_declares_one(counter, stale):
    rig = LoadCellRig(dataclasses.replace(REAL, sample_counter=counter))
    h = LoopHarness(rig)
    held = rig.read(0.0)
    ticks = [0]

    def same_values_moving_counter(_deadline: float) -> Sample:
        ticks[0] += 1
        return Sample(held.theta, held.pressure_gauge, ticks[0])

    rig.read = same_values_moving_counter  # type: ignore[method-assign]
    h.step(5)
    assert h.loop.supervisor.stale_in_a_row == (4 if stale else 0)


def test_the_loop_refuses_a_rate_above_the_drivers_maximum():
    rig = LoadCellRig(dataclasses.replace(REAL, max_rate_hz=500.0, default_rate_hz=500.0))
    with pytest.raises(RateRefused, match=r"at most 500 Hz.*1000 Hz"):
        ControlLoop(rig, DT, lambda _m: None)
    ControlLoop(rig, 1 / 500.0, lambda _m: None)  # at its maximum: served


def test_the_default_rate_is_the_drivers_own_and_a_faster_one_is_refused(monkeypatch):
    monkeypatch.delenv("PAMLAB_CONTROL_RATE_HZ", raising=False)
    monkeypatch.delenv("PAMLAB_MODBUS_MAX_RATE_HZ", raising=False)
    assert Settings(driver="sim").rate_hz() == 1000.0
    assert Settings(driver="modbus").rate_hz() == 500.0
    assert Settings(driver="recording-500", driver_modules=[RECORDING]).rate_hz() == 500.0
    assert Settings(driver="modbus", control_rate_hz=250.0).rate_hz() == 250.0
    with pytest.raises(RateRefused, match=r"'modbus' driver serves at most 500 Hz.*PAMLAB_CONTROL_RATE_HZ"):
        Settings(driver="modbus", control_rate_hz=1000.0).rate_hz()
    # the driver's own setting raises its maximum, and with it the rates it accepts
    monkeypatch.setenv("PAMLAB_MODBUS_MAX_RATE_HZ", "1000")
    assert driver_capabilities("modbus").max_rate_hz == 1000.0
    assert Settings(driver="modbus", control_rate_hz=1000.0).rate_hz() == 1000.0


def test_every_builtin_driver_declares_its_capabilities():
    driver_capabilities("sim")  # loads the built-in drivers
    assert {"sim", "modbus"} <= set(CAPABILITIES)
    assert driver_capabilities("sim").simulated_payload and not driver_capabilities("modbus").simulated_payload


def test_serve_refuses_a_rate_above_the_drivers_maximum_with_exit_2(capsys, tmp_path, monkeypatch):
    from app.cli import main

    monkeypatch.setenv("PAMLAB_CONTROL_RATE_HZ", "1000")
    monkeypatch.delenv("PAMLAB_MODBUS_MAX_RATE_HZ", raising=False)
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--driver", "modbus", "--database-url", f"sqlite:///{tmp_path / 'rate.db'}"])
    assert exc.value.code == 2 and "at most 500 Hz" in capsys.readouterr().err


def test_the_control_process_refuses_the_rate_before_opening_the_rig(tmp_path: Path):
    valve_log = tmp_path / "valve.log"
    config = LoopConfig(
        rate_hz=1000.0,
        driver="recording-500",
        driver_modules=(RECORDING,),
        driver_options={"record_path": str(valve_log)},
        realtime=False,
    )
    client = ControlClient(config)
    beating = threading.Event()

    def beat() -> None:
        while not beating.is_set():
            client.beat()
            time.sleep(0.02)

    threading.Thread(target=beat, daemon=True).start()
    began = time.monotonic()
    try:
        with pytest.raises(ControlUnavailable, match="'recording-500' driver serves at most 500 Hz"):
            client.start(60.0)
    finally:
        beating.set()
        client.stop()
    assert not valve_log.exists()  # the rig was never opened: not even its safe output was written
    assert time.monotonic() - began < 30.0  # refused before the warm-up, not after it
