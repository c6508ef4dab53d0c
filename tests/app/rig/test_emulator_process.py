"""`pamlab rig-emulator` as a separate process: its arguments, its clock, its HTTP endpoint, and its
framing as pymodbus's own client sees it."""

import time
import urllib.error

import pytest
from pymodbus.client import ModbusTcpClient

from app.cli import main
from app.rig import registers as r
from app.rig.emulator_process import start_emulator

MAP = r.RegisterMap()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--payload-kg", "-1"], "--payload-kg"),
        (["--port", "70000"], "--port"),
        (["--plant", "no-such-plant"], "--plant"),
        (["--rate-hz", "5"], "--rate-hz"),
        (["--drop-probability", "2"], "--drop-probability"),
        (["--payload-kg", "heavy"], "--payload-kg"),
    ],
)
def test_bad_arguments_exit_2_naming_the_argument(args, message, capsys):
    with pytest.raises(SystemExit) as exited:
        main(["rig-emulator", *args])
    assert exited.value.code == 2
    assert message in capsys.readouterr().err


def read_status(client: ModbusTcpClient) -> r.DeviceStatus:
    reply = client.read_holding_registers(MAP.status_base, count=r.STATUS_COUNT, device_id=1)
    assert not reply.isError()
    return MAP.decode_status(reply.registers)


def test_the_device_samples_on_its_own_clock_not_per_request(emulator):
    client = ModbusTcpClient("127.0.0.1", port=emulator.port, timeout=5)
    assert client.connect()
    try:
        first, t0 = read_status(client).sample_count, time.monotonic()
        time.sleep(0.5)
        second, t1 = read_status(client).sample_count, time.monotonic()
        # 2 kHz whatever the requests do: two requests, about a thousand samples between them
        assert second - first == pytest.approx(2000.0 * (t1 - t0), rel=0.1, abs=40)
        assert read_status(client).sample_period_s == pytest.approx(0.0005, abs=1e-6)
    finally:
        client.close()


def test_pymodbus_writes_and_reads_the_map_through_functions_16_3_and_23(emulator):
    client = ModbusTcpClient("127.0.0.1", port=emulator.port, timeout=5)
    assert client.connect()
    try:
        assert not client.write_registers(MAP.command_base, MAP.encode_command(-0.25, 41, 0), device_id=1).isError()
        state = emulator.state()
        assert state["valve_command_v"] == pytest.approx(-0.25, abs=1e-9) and state["watchdog"] == 41
        reply = client.readwrite_registers(
            read_address=MAP.command_base,
            read_count=r.COMMAND_COUNT,
            write_address=MAP.command_base,
            values=MAP.encode_command(0.5, 42, 0),
            device_id=1,
        )
        assert MAP.decode_command(reply.registers) == pytest.approx((0.5, 42, 0))
        assert client.read_holding_registers(65530, count=10, device_id=1).isError()  # past the end
        assert client.read_holding_registers(MAP.status_base, count=1, device_id=7).isError()  # not its unit
    finally:
        client.close()


def test_http_sets_payload_and_faults_and_refuses_nonsense(emulator):
    assert emulator.http("POST", "/payload", {"payload_kg": 23, "ramp_s": 0})["payload_kg"] == 23.0
    faults = emulator.faults(latency_ms=5, jitter_ms=1, frozen=True)["faults"]
    assert faults["latency_ms"] == 5 and faults["jitter_ms"] == 1 and faults["frozen"] is True
    assert emulator.faults(clear=True)["faults"]["latency_ms"] == 0
    for body in ({"payload_kg": 80}, {"payload_kg": "a lot"}, {}):
        with pytest.raises(urllib.error.HTTPError) as refused:
            emulator.http("POST", "/payload", body)
        assert refused.value.code == 400
    with pytest.raises(urllib.error.HTTPError) as refused:
        emulator.faults(smoke=True)
    assert refused.value.code == 400


def test_payload_from_the_command_line(tmp_path):
    emu = start_emulator("--payload-kg", "23", "--payload-change", "0.5:30:0", log=tmp_path / "emu.log")
    try:
        assert emu.state()["payload_kg"] == 23.0
        time.sleep(1.0)
        assert emu.state()["payload_kg"] == 30.0
    finally:
        emu.stop()
