"""The built-in simulated rig: the pamcore plant, stepped once per tick, behind the driver contract."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from app.control.drivers import Capabilities, DriverConfig, Sample, register
from app.control.drivers.sim_memory import ArmMemory
from pamcore.plant import PlantParams, default_plant, plant_preset
from pamcore.plant_file import plant_with_overrides
from pamcore.rig import SimulatedRig

# the plant's RK4 step is cheap: the rate is bounded by the loop's own budget, not by a link
CAPABILITIES = Capabilities(
    max_rate_hz=2000.0, default_rate_hz=1000.0, simulated=True, simulated_payload=True, sample_counter=True
)


class SimulatorDriver:
    """The arm hangs at rest when nothing commands it; every read is a fresh sample."""

    name = "sim"
    safe_output_v = 0.0

    def __init__(
        self,
        *,
        dt: float,
        rest_angle_rad: float,
        seed: int = 0,
        params: PlantParams | None = None,
        memory: ArmMemory | None = None,
    ) -> None:
        self.rig = SimulatedRig(params or default_plant(), theta=rest_angle_rad, payload_kg=0.0, dt=dt, seed=seed)
        self.capabilities = dataclasses.replace(CAPABILITIES, plant=self.rig.params)
        self._dt = dt
        self._count = 0
        # where the arm outlives this process (app/control/drivers/sim_memory.py); None: it starts at rest
        self._memory = memory
        self.resumed = False
        if memory is not None:
            stored = memory.stored()
            if stored is not None:
                self.rig.restore(stored)
                self.resumed = True
            self._keep()

    def _keep(self) -> None:
        if self._memory is not None:
            self.rig.store(self._memory.state)
            self._memory.written()

    def read(self, deadline_s: float) -> Sample:
        sensors = self.rig.sense()
        self._count += 1
        return Sample(sensors.theta, sensors.pressure_gauge, self._count, self._count * self._dt, self.rig.payload_kg)

    def write(self, u: float) -> None:
        self.rig.apply(u)
        self._keep()

    def write_safe(self) -> None:
        self.rig.apply(self.safe_output_v)
        self._keep()

    def close(self) -> None:
        if self._memory is not None:
            self._memory.close()
            self._memory = None

    def clear_fault(self) -> None:
        pass  # a simulated rig has no latched device fault

    @property
    def payload_kg(self) -> float:
        return self.rig.payload_kg

    def change_payload(self, payload_kg: float, ramp_s: float) -> None:
        self.rig.change_payload(payload_kg, ramp_s)

    def attach_payload(self, payload_kg: float) -> None:
        """Before a run: the person was strapped in while the arm was supported, so it starts at rest."""
        self.rig.settle(self.rig.theta, payload_kg)
        self._keep()

    def info(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "simulated": True,
            "address": "in-process",
            "link": "up",
            "payload_kg": self.rig.payload_kg,
            "payload_source": "simulated",
            "angle_deg": math.degrees(self.rig.theta),
            # the arm was found where the previous control process left it (not put back at rest)
            "resumed": self.resumed,
        }


def _make(config: DriverConfig) -> SimulatorDriver:
    params = plant_preset(config.plant)  # paper-sim or rig-like, from PAMLAB_SIM_PLANT (docs/model.md)
    # PAMLAB_SIM_PLANT_FILE's overrides, checked when the settings were read (app/settings.py)
    params = plant_with_overrides(params, config.options.get("sim_plant_overrides") or {})
    rig = config.options.get("sim_rig")
    memory = ArmMemory(str(rig)) if rig else None
    return SimulatorDriver(
        dt=config.dt, rest_angle_rad=config.rest_angle_rad, seed=config.seed, params=params, memory=memory
    )


register("sim", _make, CAPABILITIES)
