"""The rig's Modbus register map: one definition for the driver, the emulator and docs/modbus.md.

All registers are holding registers (function 3 reads, 6/16 write, 23 writes then reads in one
transaction), 16 bits, big-endian as Modbus has them. Addresses here are the 0-based protocol
addresses; a PLC that numbers holding registers from 40001 shows address a as 40001 + a.

Two blocks, so that one function-23 transaction per tick writes the whole command block and reads the
whole status block:

    command block (controller -> device), at command_base:
      +0 VALVE_CMD      int16   valve command, offset from the closed centre   valve_v_per_count V
      +1 WATCHDOG       uint16  incremented by the controller every transaction (wraps 65535 -> 0)
      +2 CONTROL        uint16  bit 0 FAULT_RESET: a 0 -> 1 transition asks the device to clear a latched trip

    status block (device -> controller), at status_base:
      +0 STATUS         uint16  StatusBit flags
      +1 SAMPLE_COUNT_HI uint16 device sensor-sample counter, high word (uint32, wraps)
      +2 SAMPLE_COUNT_LO uint16 low word
      +3 ANGLE          int16   joint angle                                    angle_rad_per_count rad
      +4 PRESSURE       int16   muscle gauge pressure                          pressure_pa_per_count Pa
      +5 VALVE_APPLIED  int16   what the valve amplifier is driven with now    valve_v_per_count V
      +6 WATCHDOG_ECHO  uint16  the last WATCHDOG value the device saw
      +7 SAMPLE_PERIOD_US uint16 the device's sensor-sample period [us], constant
      +8 PAYLOAD        uint16  the payload on the arm, measured (load cell) or emulated  payload_kg_per_count kg;
                                PAYLOAD_NONE: the device cannot say
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntFlag

COMMAND_COUNT = 3
STATUS_COUNT = 9

# offsets inside the command block
VALVE_CMD = 0
WATCHDOG = 1
CONTROL = 2

# offsets inside the status block
STATUS = 0
SAMPLE_COUNT_HI = 1
SAMPLE_COUNT_LO = 2
ANGLE = 3
PRESSURE = 4
VALVE_APPLIED = 5
WATCHDOG_ECHO = 6
SAMPLE_PERIOD_US = 7
PAYLOAD = 8
PAYLOAD_NONE = 0xFFFF  # the PAYLOAD register of a device that does not measure the payload

WATCHDOG_TIMEOUT_S = 0.050  # the device holds the valve at centre after this long without a new counter
RESET_CENTRE_BAND_V = 0.05  # a fault reset is accepted only with the command this close to centre
VALVE_LIMIT_V = 5.0  # the amplifier's range; the device clips commands to it


class StatusBit(IntFlag):
    READY = 1 << 0  # armed: the valve follows VALVE_CMD
    WATCHDOG_TRIPPED = 1 << 1  # latched: the counter stopped (or the device just powered up)
    VALVE_HELD = 1 << 2  # the device holds the valve at its closed centre, whatever VALVE_CMD says
    SENSOR_FAULT = 1 << 3  # the device's own sensor diagnostics (wire break, out of range)
    DEVICE_FAULT = 1 << 15  # anything else the device cannot run with


class ControlBit(IntFlag):
    FAULT_RESET = 1 << 0


FAULT_BITS = StatusBit.WATCHDOG_TRIPPED | StatusBit.SENSOR_FAULT | StatusBit.DEVICE_FAULT


@dataclass(frozen=True)
class RegisterMap:
    """Where the blocks are and how counts scale to SI. The defaults are the documented map."""

    command_base: int = 0
    status_base: int = 100
    valve_v_per_count: float = 0.001  # 1 mV
    angle_rad_per_count: float = math.radians(0.01)  # 0.01 deg
    pressure_pa_per_count: float = 100.0  # 0.1 kPa
    payload_kg_per_count: float = 0.01  # 10 g

    def __post_init__(self) -> None:
        for name in ("command_base", "status_base"):
            if not 0 <= getattr(self, name) <= 0xFFFF:
                raise ValueError(f"{name} must be a register address 0..65535")
        if self.command_base < self.status_base + STATUS_COUNT and self.status_base < self.command_base + COMMAND_COUNT:
            raise ValueError("the command and status blocks overlap")
        for name in ("valve_v_per_count", "angle_rad_per_count", "pressure_pa_per_count", "payload_kg_per_count"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number")

    # -- command block ----------------------------------------------------------------------------
    def encode_command(self, u_v: float, watchdog: int, control: int) -> list[int]:
        """Registers of the command block. A command that is not a number becomes the closed centre."""
        if not math.isfinite(u_v):
            u_v = 0.0
        u_v = min(max(u_v, -VALVE_LIMIT_V), VALVE_LIMIT_V)
        return [to_int16(u_v / self.valve_v_per_count), watchdog & 0xFFFF, control & 0xFFFF]

    def decode_command(self, registers: Sequence[int]) -> tuple[float, int, int]:
        """(valve command [V], watchdog counter, control word) from the command block."""
        return from_int16(registers[VALVE_CMD]) * self.valve_v_per_count, registers[WATCHDOG], registers[CONTROL]

    # -- status block -----------------------------------------------------------------------------
    def encode_status(self, status: DeviceStatus) -> list[int]:
        regs = [0] * STATUS_COUNT
        regs[STATUS] = int(status.bits) & 0xFFFF
        regs[SAMPLE_COUNT_HI] = (status.sample_count >> 16) & 0xFFFF
        regs[SAMPLE_COUNT_LO] = status.sample_count & 0xFFFF
        regs[ANGLE] = to_int16(status.angle_rad / self.angle_rad_per_count)
        regs[PRESSURE] = to_int16(status.pressure_gauge_pa / self.pressure_pa_per_count)
        regs[VALVE_APPLIED] = to_int16(status.valve_applied_v / self.valve_v_per_count)
        regs[WATCHDOG_ECHO] = status.watchdog_echo & 0xFFFF
        regs[SAMPLE_PERIOD_US] = min(max(round(status.sample_period_s * 1e6), 0), 0xFFFF)
        payload = status.payload_kg
        if payload is None or not math.isfinite(payload):
            regs[PAYLOAD] = PAYLOAD_NONE
        else:
            regs[PAYLOAD] = min(max(round(payload / self.payload_kg_per_count), 0), PAYLOAD_NONE - 1)
        return regs

    def decode_status(self, registers: Sequence[int]) -> DeviceStatus:
        if len(registers) < STATUS_COUNT:
            raise ValueError(f"the status block has {STATUS_COUNT} registers, got {len(registers)}")
        return DeviceStatus(
            bits=StatusBit(registers[STATUS]),
            sample_count=(registers[SAMPLE_COUNT_HI] << 16) | registers[SAMPLE_COUNT_LO],
            angle_rad=from_int16(registers[ANGLE]) * self.angle_rad_per_count,
            pressure_gauge_pa=from_int16(registers[PRESSURE]) * self.pressure_pa_per_count,
            valve_applied_v=from_int16(registers[VALVE_APPLIED]) * self.valve_v_per_count,
            watchdog_echo=registers[WATCHDOG_ECHO],
            sample_period_s=registers[SAMPLE_PERIOD_US] * 1e-6,
            payload_kg=None if registers[PAYLOAD] == PAYLOAD_NONE else registers[PAYLOAD] * self.payload_kg_per_count,
        )


@dataclass(frozen=True)
class DeviceStatus:
    bits: StatusBit
    sample_count: int  # uint32
    angle_rad: float
    pressure_gauge_pa: float
    valve_applied_v: float
    watchdog_echo: int
    sample_period_s: float
    payload_kg: float | None = None  # measured or emulated; None: the device cannot say

    @property
    def faults(self) -> StatusBit:
        return self.bits & FAULT_BITS


def to_int16(value: float) -> int:
    """A signed value rounded and saturated to int16, as the unsigned 16-bit word Modbus carries."""
    n = min(max(round(value), -0x8000), 0x7FFF)
    return n & 0xFFFF


def from_int16(word: int) -> int:
    return word - 0x10000 if word & 0x8000 else word
