"""Payload adaptation in the control process: the online payload estimate and the payload-scheduled gains,
as one object the loop asks once per tick. The numerics are pamcore's (payload_estimate, gain_schedule);
this only puts them together in the order a tick needs them, and calibrates the estimator for the rig
(rig_estimator_params). The loop (app/control/proc/loop.py) calls it as below.

Per tick, after the driver read and before the controller update::

    out = self.adaptive.tick(theta, pressure, self.dt, self.model_payload_kg, self.controller, reference)
    # out.model_payload_kg: the payload to put in Measurement(...) for the feedforward this tick
    # out.gains: a new gain set to hand over bumplessly with self.controller.set_gains(out.gains), or None
    # out.events: [(kind, data)] to record with self._event(kind, wall, "schedule", data)
    # out.estimate_kg / sigma_kg / confidence: for the telemetry row (three new ring columns)

At a run start (_start_run), after the controller is built: ``self.adaptive = Adaptive.for_run(...)`` with
the run's schedule (or None) and feed option, then ``controller.set_gains(self.adaptive.initial_gains(typed))``
when there is a schedule. Its cost per tick is measured in the report of issue 10 (tens of microseconds).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

from app.control.drivers import Capabilities
from app.control.shared.commands import EventKind
from app.rig.payload_holds import ANGLES_DEG, PAYLOADS_KG
from pamcore.controllers.base import Controller, Measurement, Reference
from pamcore.controllers.gains import Gains
from pamcore.gain_schedule import GainSchedule, GainScheduler
from pamcore.payload_estimate import (
    EstimatorParams,
    FeedPolicy,
    PayloadEstimator,
    calibrate,
    calibration_holds,
    fed_payload,
    handover,
)
from pamcore.plant import PlantParams, nominal_model

# holds a simulated rig is calibrated on: four payloads at two angles (two pressures per payload)
CALIBRATION_PAYLOADS_KG = PAYLOADS_KG
CALIBRATION_ANGLES_DEG = ANGLES_DEG


@functools.cache
def calibrated_for(plant: PlantParams) -> EstimatorParams:
    """The estimator calibrated on a simulated rig, as on a real one with weights: holds at known payloads
    (pamcore.payload_estimate.calibration_holds) fitted for the rig's muscle force against the model's.
    About 0.3 s of simulation, once per plant and process."""
    return calibrate(nominal_model(), calibration_holds(plant, CALIBRATION_PAYLOADS_KG, CALIBRATION_ANGLES_DEG))


@functools.cache
def calibrated_on(holds: tuple[tuple[float, float, float, float], ...]) -> EstimatorParams:
    """The estimator calibrated on a rig's own holds at known payloads (app/rig/payload_holds.py)."""
    return calibrate(nominal_model(), holds)


def rig_estimator_params(capabilities: Capabilities) -> EstimatorParams:
    """The estimator's parameters for the rig a driver drives: a simulated rig (its capabilities name the
    plant it runs) is calibrated on its plant, another rig on the holds its driver was given (a Modbus rig:
    PAMLAB_MODBUS_PAYLOAD_HOLDS_FILE); without, the uncalibrated balance, whose sigma carries the model's
    force uncertainty (docs/model.md §2.1), so it is seldom confident enough to be fed."""
    if capabilities.plant is not None:
        return calibrated_for(capabilities.plant)
    if capabilities.calibration_holds:
        return calibrated_on(capabilities.calibration_holds)
    return EstimatorParams()


@dataclass
class TickAdaptation:
    model_payload_kg: float
    gains: Gains | None
    events: list[tuple[EventKind, dict[str, Any]]]
    estimate_kg: float
    sigma_kg: float
    confidence: float


@dataclass
class Adaptive:
    """The estimator always runs (its figures are recorded); feed: the feedforward and the schedule use
    the estimate (FeedPolicy) instead of the typed payload; schedule: gains follow that payload."""

    estimator: PayloadEstimator
    typed_kg: float
    feed: bool = False
    policy: FeedPolicy = field(default_factory=FeedPolicy)
    scheduler: GainScheduler | None = None
    told_kg: float = math.nan
    latched_kg: float = math.nan
    recorded_kg: float = math.nan  # the estimate last recorded as an event
    record_step_kg: float = 1.0  # a used estimate that moves this far is recorded again

    @staticmethod
    def for_run(
        model: PlantParams,
        typed_kg: float,
        *,
        feed: bool = False,
        schedule: GainSchedule | None = None,
        params: EstimatorParams | None = None,
        policy: FeedPolicy | None = None,
    ) -> Adaptive:
        return Adaptive(
            PayloadEstimator(model, params),
            typed_kg,
            feed,
            policy or FeedPolicy(),
            GainScheduler(schedule) if schedule is not None else None,
            told_kg=typed_kg,
        )

    def initial_gains(self, payload_kg: float) -> Gains | None:
        return self.scheduler.start_at(payload_kg) if self.scheduler is not None else None

    def tick(
        self,
        theta_m: float,
        pressure_m: float,
        dt: float,
        typed_kg: float,
        controller: Controller | None = None,
        reference: Reference | None = None,
    ) -> TickAdaptation:
        """One tick: estimate, the payload the model is told, and any scheduled gain step. With the
        controller and this tick's reference, a change of the told payload is handed over bumplessly
        (pamcore.payload_estimate.handover); the loop applies scheduled gains itself (set_gains)."""
        estimate = self.estimator.step(theta_m, pressure_m, dt)
        before = self.told_kg
        events: list[tuple[EventKind, dict[str, Any]]] = []
        if self.feed:
            self.told_kg, self.latched_kg = fed_payload(
                self.policy, typed_kg, self.told_kg, self.latched_kg, estimate, dt
            )
            latched = self.latched_kg
            if math.isfinite(latched) and not abs(latched - self.recorded_kg) < self.record_step_kg:
                self.recorded_kg = latched
                events.append((EventKind.PAYLOAD_ESTIMATE_USED, {"estimate_kg": latched, "confidence": estimate[2]}))
        else:
            self.told_kg = typed_kg
        if controller is not None and reference is not None and math.isfinite(before):
            handover(controller, reference, Measurement(theta_m, pressure_m, before), before, self.told_kg)
        gains = None
        if self.scheduler is not None:
            gains, event = self.scheduler.step(self.told_kg, dt)
            if event is not None:
                events.append((EventKind(event.pop("kind")), event))
        return TickAdaptation(self.told_kg, gains, events, *estimate)
