"""The driver contract: the one interface between the control loop and a rig, simulated or real.

The loop asks a driver only what this contract says: read a sample within the tick's deadline, write a
valve command, write the safe output, describe itself. It never asks for a driver's class. Drivers are
found by name in DRIVERS; each one builds itself from a DriverConfig and, for hardware, its own
settings (environment variables with its own prefix).

Two ways a read can fail:
- StaleRead: nothing fresh this tick (late, lost, or the same sample again). The supervisor counts
  these and trips FAULT after a configured number in a row: a link that hiccups once is not a fault.
- DriverFault: the rig is gone (I/O error, device watchdog, device fault bit). FAULT at once.
  RigLost, a DriverFault, says the rig itself went away (the connection was closed, reset or refused:
  restarted, powered off, unplugged): a run it cuts off is `aborted`, not `failed`, since nothing in
  the control went wrong.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable


class DriverFault(RuntimeError):
    """The driver lost the rig (I/O error, device watchdog, device fault)."""


class StaleRead(DriverFault):
    """No fresh sample within this tick's deadline."""


class RigLost(DriverFault):
    """The rig went away: its connection was closed, reset or refused (restarted, powered off, cable out)."""


@dataclass(frozen=True)
class Sample:
    theta: float  # rad, as the encoder reports it
    pressure_gauge: float  # Pa
    counter: int = -1  # the device's own sample counter, where it has one (-1: none)
    device_time_s: float | None = None  # the device's own timestamp, where it has one
    payload_kg: float | None = None  # the payload on the arm as the rig measures or emulates it, where it can


@dataclass(frozen=True)
class DriverConfig:
    dt: float  # control period [s]
    rest_angle_rad: float
    seed: int = 0
    plant: str = "paper-sim"  # plant preset, for simulated drivers
    options: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Driver(Protocol):
    name: str
    simulated: bool
    safe_output_v: float  # the command that holds the arm: the valve at its closed centre
    max_rate_hz: float  # the fastest control rate the driver can serve

    def read(self, deadline_s: float) -> Sample:
        """This tick's sample; StaleRead when none arrives within deadline_s, DriverFault when lost."""
        ...

    def write(self, u: float) -> None:
        """Apply valve command u [V offset from centre]."""
        ...

    def write_safe(self) -> None:
        """Put the valve at the safe output now, whatever the state; must not raise."""
        ...

    def close(self) -> None: ...

    def clear_fault(self) -> None:
        """At an operator's reset of FAULT: reconnect and clear the device's latched fault, or raise
        DriverFault saying why it cannot."""
        ...

    def info(self) -> dict[str, Any]:
        """Name, address, link state, round-trip time, stale reads: for status and run records."""
        ...


@runtime_checkable
class PayloadDriver(Driver, Protocol):
    """A simulated rig whose payload the service may set (a person getting in or out)."""

    @property
    def payload_kg(self) -> float: ...

    def attach_payload(self, payload_kg: float) -> None: ...

    def change_payload(self, payload_kg: float, ramp_s: float) -> None: ...


DriverFactory = Callable[[DriverConfig], Driver]
DRIVERS: dict[str, DriverFactory] = {}


def register(name: str, factory: DriverFactory) -> None:
    DRIVERS[name] = factory


def make_driver(name: str, config: DriverConfig) -> Driver:
    _load_builtin()
    try:
        factory = DRIVERS[name]
    except KeyError:
        raise ValueError(f"unknown driver {name!r}; this build has: {', '.join(sorted(DRIVERS))}") from None
    return factory(config)


def _load_builtin() -> None:
    # imported here, not at the top: a driver module may import this one for the contract
    from app.control.drivers import modbus, sim  # noqa: F401
