"""Drivers: the one interface between the control loop and a rig, simulated or real.

A hardware driver implements the same four methods against its I/O (DAQ, fieldbus) and is registered
in DRIVERS; a read that fails raises DriverFault and the loop goes to FAULT with the valve at centre.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

from pamcore.plant import PlantParams, default_plant, plant_preset
from pamcore.rig import Sensors, SimulatedRig


class DriverFault(RuntimeError):
    """The driver lost the rig (I/O error, watchdog)."""


class Driver(Protocol):
    name: str
    simulated: bool

    def read(self) -> Sensors: ...

    def write(self, u: float) -> None: ...

    def close(self) -> None: ...

    def info(self) -> dict[str, Any]: ...


class SimulatorDriver:
    """The pamcore plant, stepped once per tick: the arm hangs at rest when nothing commands it."""

    name = "sim"
    simulated = True

    def __init__(self, *, dt: float, rest_angle_rad: float, seed: int = 0, params: PlantParams | None = None) -> None:
        self.rig = SimulatedRig(params or default_plant(), theta=rest_angle_rad, payload_kg=0.0, dt=dt, seed=seed)

    def read(self) -> Sensors:
        return self.rig.sense()

    def write(self, u: float) -> None:
        self.rig.apply(u)

    def close(self) -> None:
        pass

    @property
    def payload_kg(self) -> float:
        return self.rig.payload_kg

    def change_payload(self, payload_kg: float, ramp_s: float) -> None:
        self.rig.change_payload(payload_kg, ramp_s)

    def attach_payload(self, payload_kg: float) -> None:
        """Before a run: the person was strapped in while the arm was supported, so it starts at rest."""
        self.rig.settle(self.rig.theta, payload_kg)

    def info(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "simulated": True,
            "payload_kg": self.rig.payload_kg,
            "angle_deg": math.degrees(self.rig.theta),
        }


def make_driver(
    name: str, *, dt: float, rest_angle_rad: float, seed: int = 0, plant: str | None = None
) -> SimulatorDriver:
    """`plant`: the simulator's preset (paper-sim, rig-like); None reads PAMLAB_SIM_PLANT through Settings,
    so the spawned control process picks it up from the environment it inherits."""
    if name == "sim":
        if plant is None:
            from app.settings import Settings

            plant = Settings().sim_plant
        return SimulatorDriver(dt=dt, rest_angle_rad=rest_angle_rad, seed=seed, params=plant_preset(plant))
    raise ValueError(f"unknown driver {name!r}; this build has: sim")
