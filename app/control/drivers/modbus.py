"""The rig over Modbus TCP: an I/O controller (PLC, DAQ box) with the register map of docs/modbus.md.

One transaction per tick. read() performs a single function-23 exchange that writes the command block
(valve command, watchdog counter, control word) and reads the status block (status word, sample counter,
angle, pressure) back. The valve command it carries is the one write() stored on the previous tick:
write() itself does no I/O. So a command computed at tick k reaches the device at tick k+1, one period
later (2 ms at 500 Hz) than a second transaction inside tick k would deliver it. That is the price of not
spending the tick on two round trips, and it is the better half of the trade: the sample the controller
uses is fresh from this tick's exchange (measurement delay = half a round trip), the extra delay sits on
the actuation side, in series with the valve's own transport delay (6 ms in the plant model), and the
watchdog counter moves once per tick whatever the loop does with the sample. The alternative (write()
exchanging, read() returning what the previous write brought back) has the same loop delay but puts it
on the measurement, so every sample the supervisor checks would already be a period old.

The exception is write_safe(): when the valve is not known to be at centre it exchanges at once, so the
safe output never waits for a next tick that may not come. It never raises.

Failures, as the contract has them:
- StaleRead: no reply within the read's deadline (late or dropped), or the same device sample again
  (the sample counter did not move: a frozen sensor). The link stays up; a reply that comes late is
  discarded by its transaction id at the next exchange.
- DriverFault: the connection is lost (RigLost: closed, reset or refused, as when the device restarts),
  the device answers with a Modbus exception, or its status word shows a fault (watchdog tripped, sensor
  or device fault). A lost link stays down until clear_fault().

The wire is ModbusLink (modbus_link.py): pymodbus encodes and decodes, the link owns the socket so a
read's deadline is hard (pymodbus's own client restarts its timeout after skipping a late reply). No
retries and no reconnects behind the loop's back: how many stale reads make a fault is the supervisor's
decision, and a lost link is reconnected only by clear_fault().

read(deadline_s) takes the time it may wait, in seconds from the call (capped at read_timeout_s). Opening
the driver takes the rig's exclusive lock (app.rig.lock) and runs the device's fault-clear procedure:
whoever talks to the rig owns it, and a second opener gets RigBusy naming the first.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict
from pymodbus.pdu.register_message import ReadWriteMultipleRegistersRequest

from app.control.drivers import (
    Capabilities,
    DriverConfig,
    DriverFault,
    RigLost,
    Sample,
    StaleRead,
    check_rate,
    register,
)
from app.control.drivers.modbus_link import LinkLost, ModbusLink, NoReply
from app.rig import registers as r
from app.rig.lock import RigLock, acquire_rig_lock, check_rig_free
from app.rig.payload_holds import load_holds

# a Modbus rig's round trip leaves no margin at 1 kHz (docs/modbus.md): its default rate, where it serves that
DEFAULT_RATE_HZ = 500.0
RTT_WINDOW = 4096  # round trips kept for p50/p99 (4 s at 1 kHz)
RESET_POLL_S = 0.002
RESET_HOLD_EXCHANGES = 10
CLEAR_EXCHANGE_TIMEOUT_S = 0.05


class ModbusSettings(BaseSettings):
    """PAMLAB_MODBUS_* environment variables."""

    model_config = SettingsConfigDict(env_prefix="PAMLAB_MODBUS_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(502, ge=1, le=65535, description="502 is Modbus TCP's; the emulator defaults to 5020")
    unit: int = Field(1, ge=0, le=255, description="Modbus unit (device) id")
    connect_timeout_s: float = Field(0.5, gt=0, le=10)
    read_timeout_s: float = Field(0.002, gt=0, le=1, description="longest a read waits, whatever the loop allows")
    safe_write_timeout_s: float = Field(0.005, gt=0, le=1, description="how long write_safe waits for its reply")
    reset_timeout_s: float = Field(0.5, gt=0, le=10, description="how long the fault-clear procedure may take")
    max_rate_hz: float = Field(500.0, ge=10, le=2000, description="fastest control rate served (bench_modbus)")
    command_base: int = Field(0, ge=0, le=65535)
    status_base: int = Field(100, ge=0, le=65535)
    valve_v_per_count: float = Field(0.001, gt=0)
    angle_deg_per_count: float = Field(0.01, gt=0)
    pressure_pa_per_count: float = Field(100.0, gt=0)
    payload_kg_per_count: float = Field(0.01, gt=0)
    payload_holds_file: Path | None = Field(
        None, description="holds at known payloads on this rig, for the payload estimate (app/rig/payload_holds.py)"
    )

    def register_map(self) -> r.RegisterMap:
        return r.RegisterMap(
            command_base=self.command_base,
            status_base=self.status_base,
            valve_v_per_count=self.valve_v_per_count,
            angle_rad_per_count=math.radians(self.angle_deg_per_count),
            pressure_pa_per_count=self.pressure_pa_per_count,
            payload_kg_per_count=self.payload_kg_per_count,
        )

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"


def capabilities(settings: ModbusSettings) -> Capabilities:
    """A real rig, its rate bounded by the link (PAMLAB_MODBUS_MAX_RATE_HZ), its samples counted by the device,
    with the holds its payload estimate is calibrated on (PAMLAB_MODBUS_PAYLOAD_HOLDS_FILE; HoldsError)."""
    holds = load_holds(settings.payload_holds_file) if settings.payload_holds_file is not None else ()
    return Capabilities(
        max_rate_hz=settings.max_rate_hz,
        default_rate_hz=min(DEFAULT_RATE_HZ, settings.max_rate_hz),
        sample_counter=True,
        calibration_holds=holds,
    )


class ModbusDriver:
    name = "modbus"
    safe_output_v = 0.0

    def __init__(self, settings: ModbusSettings, dt: float) -> None:
        self.settings = settings
        self.capabilities = capabilities(settings)
        # the control process refuses such a rate before opening any driver; this guards other openers
        check_rate(self.name, 1.0 / dt, self.capabilities)
        self.map = settings.register_map()
        self.address = settings.address
        # quiet: pymodbus's framer logs every skipped late reply at ERROR, which at 1 kHz would cost the loop
        # its deadline; this driver counts stale reads itself and reports them in info()
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
        self._lock: RigLock | None = acquire_rig_lock(self.address)  # RigBusy names the holder
        self._link = ModbusLink(settings.host, settings.port, settings.unit)
        self._command_v = self.safe_output_v
        self._sent_centre = False  # the last exchange that got a reply carried the closed centre
        self._safe_tried = False  # write_safe already exchanged once since the last reply
        self._watchdog = 0
        self._control = 0
        self._last_counter: int | None = None
        self._rtt = deque[float](maxlen=RTT_WINDOW)
        self.link = "down"
        self.last_error = ""
        self.stale_reads = 0
        self.exchanges = 0
        self.status: r.DeviceStatus | None = None
        try:
            self.clear_fault()
        except BaseException:
            self.close()
            raise

    # -- the contract -----------------------------------------------------------------------------
    def read(self, deadline_s: float) -> Sample:
        if self.link != "up":
            raise RigLost(f"modbus {self.address}: link {self.link}: {self.last_error}")
        timeout_s = min(deadline_s, self.settings.read_timeout_s)
        try:
            status = self._exchange(timeout_s)
        except NoReply:
            self.stale_reads += 1
            raise StaleRead(f"modbus {self.address}: no reply within {timeout_s * 1e3:.2f} ms") from None
        if not _ready(status):
            self.last_error = f"device status {_bit_names(status.bits)}"
            raise DriverFault(f"modbus {self.address}: {self.last_error}")
        if status.sample_count == self._last_counter:
            self.stale_reads += 1
            raise StaleRead(f"modbus {self.address}: sample {status.sample_count} again (sensor not sampling)")
        self._last_counter = status.sample_count
        return Sample(
            status.angle_rad,
            status.pressure_gauge_pa,
            status.sample_count,
            status.sample_count * status.sample_period_s,
            status.payload_kg,
        )

    def write(self, u: float) -> None:
        # carried by the next read's exchange (module docstring); a command that is no number is the centre
        self._command_v = u if math.isfinite(u) else self.safe_output_v

    def write_safe(self) -> None:
        self._command_v = self.safe_output_v
        if self._sent_centre or self._safe_tried or self.link != "up":
            # at centre already; or tried and no reply: the next read carries the centre, and a silent or
            # lost device holds the valve by its own watchdog. Never wait twice: this runs on every tick of FAULT.
            return
        self._safe_tried = True
        try:
            self._exchange(self.settings.safe_write_timeout_s)
        except Exception as exc:  # the safe output must not raise; the device watchdog is the backstop
            self.last_error = f"write_safe: {exc}"

    def close(self) -> None:
        self.write_safe()
        self._link.close()
        self.link = "closed"
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def clear_fault(self) -> None:
        """The device's fault-clear procedure (docs/modbus.md): reconnect if needed, command the closed
        centre with a live watchdog counter, raise FAULT_RESET until the device reports READY, lower it.
        For opening the driver and for the operator's reset; blocks up to reset_timeout_s."""
        self._command_v = self.safe_output_v
        self._last_counter = None
        if self.link != "up":
            self._connect()
        give_up = time.monotonic() + self.settings.reset_timeout_s
        while True:
            status = self._settle(0, give_up)  # centre, FAULT_RESET low: the next raise is an edge
            if _ready(status):
                break
            for _ in range(RESET_HOLD_EXCHANGES):  # hold it high while the device takes it in
                status = self._settle(r.ControlBit.FAULT_RESET, give_up)
                if _ready(status):
                    break
                time.sleep(RESET_POLL_S)
            if _ready(status):
                self._settle(0, give_up)
                break
            if time.monotonic() > give_up:  # it answers, but its fault stays (a sensor fault's cause remains)
                raise DriverFault(
                    f"modbus {self.address}: the device did not clear its fault in "
                    f"{self.settings.reset_timeout_s:g} s ({_bit_names(status.bits)})"
                )
        self.last_error = ""

    def _settle(self, control: int, give_up: float) -> r.DeviceStatus:
        """Exchange with this control word until a reply comes; a late one is no fault while time is left."""
        self._control = control
        try:
            while True:
                try:
                    return self._exchange(min(CLEAR_EXCHANGE_TIMEOUT_S, max(give_up - time.monotonic(), 1e-3)))
                except NoReply:
                    if time.monotonic() > give_up:
                        status = _bit_names(self.status.bits) if self.status else "no reply"
                        raise DriverFault(
                            f"modbus {self.address}: the device did not clear its fault in "
                            f"{self.settings.reset_timeout_s:g} s ({status})"
                        ) from None
        finally:
            self._control = 0

    def info(self) -> dict[str, Any]:
        rtt = np.array(self._rtt) if self._rtt else None
        status = self.status
        return {
            "name": self.name,
            "simulated": False,
            "address": f"{self.address}/{self.settings.unit}",
            "link": self._link_state(),
            "rtt_p50_ms": float(np.percentile(rtt, 50) * 1e3) if rtt is not None else None,
            "rtt_p99_ms": float(np.percentile(rtt, 99) * 1e3) if rtt is not None else None,
            "stale_reads": self.stale_reads,
            "exchanges": self.exchanges,
            "device_status": _bit_names(status.bits) if status else None,
            "device_sample_count": status.sample_count if status else None,
            # what the device says is on the arm (a load cell; the emulator: its emulated payload), or None
            "payload_kg": status.payload_kg if status else None,
            "payload_source": "device" if status and status.payload_kg is not None else None,
            "max_rate_hz": self.capabilities.max_rate_hz,
            "last_error": self.last_error,
        }

    def _link_state(self) -> str:
        status = self.status
        if self.link == "up" and status is not None and (status.faults or not status.bits & r.StatusBit.READY):
            return "device fault"
        return self.link

    # -- the wire ---------------------------------------------------------------------------------
    def _connect(self) -> None:
        try:
            self._link.connect(self.settings.connect_timeout_s)
        except LinkLost as exc:
            self.link = "down"
            self.last_error = str(exc)
            raise RigLost(f"modbus {self.address}: {exc}") from None
        self.link = "up"

    def _exchange(self, timeout_s: float) -> r.DeviceStatus:
        """One function-23 transaction: the command block out, the status block back."""
        self._watchdog = (self._watchdog + 1) & 0xFFFF
        command_v = self._command_v
        values = self.map.encode_command(command_v, self._watchdog, self._control)
        request = ReadWriteMultipleRegistersRequest(
            read_address=self.map.status_base,
            read_count=r.STATUS_COUNT,
            write_address=self.map.command_base,
            write_registers=values,
        )
        began = time.perf_counter()
        try:
            reply = self._link.exchange(request, timeout_s)
        except LinkLost as exc:
            self._lost(str(exc))
        self._rtt.append(time.perf_counter() - began)
        self.exchanges += 1
        if reply.isError():
            self.last_error = f"device answered with Modbus exception {getattr(reply, 'exception_code', '?')}"
            raise DriverFault(f"modbus {self.address}: {self.last_error}")
        registers = getattr(reply, "registers", [])
        if reply.function_code != request.function_code or len(registers) != r.STATUS_COUNT:
            self.last_error = f"device answered function {reply.function_code} with {len(registers)} registers"
            raise DriverFault(f"modbus {self.address}: {self.last_error}")
        self._sent_centre = command_v == self.safe_output_v
        self._safe_tried = False
        self.status = self.map.decode_status(registers)
        return self.status

    def _lost(self, why: str) -> NoReturn:
        self._link.close()
        self.link = "down"
        self.last_error = why
        self._sent_centre = False
        raise RigLost(f"modbus {self.address}: link lost: {why}")


def _ready(status: r.DeviceStatus) -> bool:
    return not status.faults and bool(status.bits & r.StatusBit.READY)


def _bit_names(bits: r.StatusBit) -> str:
    names = [b.name for b in r.StatusBit if b in bits and b.name]
    return "|".join(names) or "0"


def _make(config: DriverConfig) -> ModbusDriver:
    return ModbusDriver(ModbusSettings(**config.options), config.dt)


register(
    "modbus", _make, lambda: capabilities(ModbusSettings()), preflight=lambda: check_rig_free(ModbusSettings().address)
)
