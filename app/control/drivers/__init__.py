"""The driver contract: the one interface between the control loop and a rig, simulated or real.

The loop asks a driver only what this contract says: read a sample within the tick's deadline, write a
valve command, write the safe output, describe itself. What a rig can do (a simulated payload, a sample
counter, its rates) it declares once, in its Capabilities: the loop and the process decide on those, never
on a driver's class or name. Drivers are found by name in DRIVERS, registered with their factory and their
capabilities (readable before the rig is opened: the service takes its default rate from them); each one
builds itself from a DriverConfig and, for hardware, its own settings (environment variables with its own
prefix).

Two ways a read can fail:
- StaleRead: nothing fresh this tick (late, lost, or the same sample again). The supervisor counts
  these and trips FAULT after a configured number in a row: a link that hiccups once is not a fault.
- DriverFault: the rig is gone (I/O error, device watchdog, device fault bit). FAULT at once.
  RigLost, a DriverFault, says the rig itself went away (the connection was closed, reset or refused:
  restarted, powered off, unplugged): a run it cuts off is `aborted`, not `failed`, since nothing in
  the control went wrong.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:  # the contract stays light to import: the web process reads capabilities too
    from pamcore.plant import PlantParams


@dataclass(frozen=True, kw_only=True)
class Capabilities:
    """What a driver's rig can do: the one place the loop and the control process learn it from."""

    max_rate_hz: float  # the fastest control rate the driver serves: a faster configured rate is refused
    default_rate_hz: float  # the control rate when none is configured
    simulated: bool = False  # a simulation: a fresh service starts it IDLE, a real arm latched in HOLD
    # the service may set the payload on the arm (a simulated person getting in or out): the driver is then
    # a PayloadDriver, and its payload is what the telemetry shows when the samples carry none
    simulated_payload: bool = False
    # the samples carry the device's own counter, so a repeated sample is known by it; else by equal values
    sample_counter: bool = False
    # the plant a simulated rig runs, for the payload estimator's calibration; None: the uncalibrated balance
    plant: PlantParams | None = None
    # a rig that is not simulated: holds at known payloads on it (angle rad, rate rad/s, gauge Pa, payload kg)
    # for the estimator's calibration (app/rig/payload_holds.py); none: the uncalibrated balance
    calibration_holds: tuple[tuple[float, float, float, float], ...] = ()

    def __post_init__(self) -> None:
        if not 0 < self.default_rate_hz <= self.max_rate_hz:
            raise ValueError(f"default_rate_hz {self.default_rate_hz:g} must be in (0, {self.max_rate_hz:g}] Hz")


class RateRefused(ValueError):
    """A control rate above what the driver declares it can serve."""


def check_rate(driver: str, rate_hz: float, capabilities: Capabilities) -> None:
    """Refuse a control rate the driver cannot serve, naming both and the setting that chose the rate."""
    if not rate_hz <= capabilities.max_rate_hz * (1 + 1e-9):
        raise RateRefused(
            f"the {driver!r} driver serves at most {capabilities.max_rate_hz:g} Hz; the loop is configured for "
            f"{rate_hz:g} Hz: lower PAMLAB_CONTROL_RATE_HZ (or leave it unset for the driver's "
            f"{capabilities.default_rate_hz:g} Hz)"
        )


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
    safe_output_v: float  # the command that holds the arm: the valve at its closed centre
    capabilities: Capabilities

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
    """A simulated rig whose payload the service may set (a person getting in or out). The loop takes a driver
    for one when its capabilities say simulated_payload, never by its type."""

    @property
    def payload_kg(self) -> float: ...

    def attach_payload(self, payload_kg: float) -> None: ...

    def change_payload(self, payload_kg: float, ramp_s: float) -> None: ...


DriverFactory = Callable[[DriverConfig], Driver]
DRIVERS: dict[str, DriverFactory] = {}
# what each registered driver declares, before a rig is opened (a callable where its own settings decide)
CAPABILITIES: dict[str, Capabilities | Callable[[], Capabilities]] = {}


# what each driver checks in the web process before a control process is started for it (a rig held by
# another process: refused in a second instead of after the control process's warm-up)
PREFLIGHTS: dict[str, Callable[[], None]] = {}


def register(
    name: str,
    factory: DriverFactory,
    capabilities: Capabilities | Callable[[], Capabilities],
    preflight: Callable[[], None] | None = None,
) -> None:
    DRIVERS[name] = factory
    CAPABILITIES[name] = capabilities
    if preflight is not None:
        PREFLIGHTS[name] = preflight


def driver_preflight(name: str, modules: Iterable[str] = ()) -> None:
    """The driver's own check that its rig can be opened by a new control process; raises saying why not."""
    for module in modules:
        importlib.import_module(module)
    _known(name)
    check = PREFLIGHTS.get(name)
    if check is not None:
        check()


def _known(name: str) -> None:
    _load_builtin()
    if name not in DRIVERS:
        raise ValueError(f"unknown driver {name!r}; this build has: {', '.join(sorted(DRIVERS))}")


def make_driver(name: str, config: DriverConfig) -> Driver:
    _known(name)
    return DRIVERS[name](config)


def driver_capabilities(name: str, modules: Iterable[str] = ()) -> Capabilities:
    """What the driver `name` declares, without opening a rig; `modules` register more drivers first."""
    for module in modules:
        importlib.import_module(module)
    _known(name)
    declared = CAPABILITIES[name]
    return declared if isinstance(declared, Capabilities) else declared()


def _load_builtin() -> None:
    # imported here, not at the top: a driver module may import this one for the contract
    from app.control.drivers import modbus, sim  # noqa: F401
