"""`pamlab rig-emulator` as a separate process: its arguments, its clock, its HTTP endpoint, and its
framing as pymodbus's own client sees it."""

import os
import select
import socket
import subprocess
import sys
import time
import urllib.error

import pytest
from pymodbus.client import ModbusTcpClient

from app.cli import main
from app.rig import registers as r
from app.rig.emulator import derive_http_port
from app.rig.emulator_process import BANNER, REPO, START_TIMEOUT_S, EmulatorProcess, start_emulator
from app.rig.modbus_server import MAX_CLIENTS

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


def test_the_http_port_follows_the_modbus_port_unless_given():
    assert derive_http_port(5020, None) == 5021
    assert derive_http_port(5030, None) == 5031  # a second emulator does not collide on 5021
    assert derive_http_port(0, None) == 0
    assert derive_http_port(5030, 6000) == 6000
    with pytest.raises(ValueError, match="--http-port"):
        derive_http_port(65535, None)


def test_an_http_port_equal_to_the_modbus_port_is_refused_naming_both(capsys):
    with pytest.raises(SystemExit) as exited:
        main(["rig-emulator", "--port", "5040", "--http-port", "5040"])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert "--http-port" in err and "--port" in err


def _free_pair() -> int:
    """A port p with p + 1 free too (checked, not guaranteed to stay free: a retry covers the race)."""
    for _ in range(50):
        with socket.socket() as a:
            a.bind(("127.0.0.1", 0))
            port = a.getsockname()[1]
            if port >= 65535:
                continue
            with socket.socket() as b:
                try:
                    b.bind(("127.0.0.1", port + 1))
                except OSError:
                    continue
        return port
    raise AssertionError("no two adjacent free ports")


def test_an_emulator_started_on_another_port_serves_http_on_the_next_one(tmp_path):
    port = _free_pair()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "rig-emulator", "--port", str(port)],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=(tmp_path / "emu.log").open("ab"),
        text=True,
    )
    try:
        assert process.stdout is not None
        ready, _, _ = select.select([process.stdout], [], [], START_TIMEOUT_S)
        line = process.stdout.readline() if ready else ""
        match = BANNER.search(line)
        assert match is not None, line
        assert int(match["port"]) == port and int(match["http"]) == port + 1
        emu = EmulatorProcess(process, port, port + 1)
        assert emu.state()["max_clients"] == MAX_CLIENTS
    finally:
        process.terminate()
        process.wait(10)
        if process.stdout is not None:
            process.stdout.close()


@pytest.mark.parametrize("cause", ["sensor_fault", "device_fault"])
def test_http_raises_and_clears_the_devices_own_faults(emulator, cause):
    state = emulator.faults(**{cause: True})
    assert state["faults"][cause] is True
    assert state["fault_bits"] == [cause.upper()]
    state = emulator.faults(clear=True)
    assert state["faults"][cause] is False and state["fault_bits"] == [cause.upper()]  # latched until reset
    with pytest.raises(urllib.error.HTTPError) as refused:
        emulator.faults(**{cause: "yes"})
    assert refused.value.code == 400
