"""Admission by simulation: before a run starts, its trajectory is simulated with the run's controller,
gains and payload on the active plant model, and a run the model says would move the arm too fast or
track it too badly is refused (422) with the prediction. The preview shows the same prediction.

Why: the reference is limited to 30 deg/s (pamcore.motion.MotionLimits), the arm is not. The paper's lift
(14 deg/s) under FF + PID at 23 kg rings around the ramp at up to 57 deg/s on paper-sim; a 10 -> 80 deg lift
in 3 s at 34 kg reaches 88 deg/s, where the supervisor's over-speed trip (90 deg/s) is the only thing left.
The figures, the bounds and what they cost are in docs/admission.md.

The speed is the supervisor's own measure (app/control/proc/supervisor.py: the angle's change over its
50-ms window) of the simulated arm's angle, without the sensor's random noise: the noise is not motion of
the person, and on its own it reads up to about 12 deg/s at rest (0.1 deg sigma over 50 ms), which no
margin of a few deg/s could absorb. The error is the run's tracking error on the simulated measured angle,
as a recorded run is scored.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from app.schemas.api import RunCreate
from app.schemas.motion import PlannedSpec
from app.services.errors import Invalid
from pamcore.controllers.base import Controller
from pamcore.controllers.gains import GainChanges
from pamcore.controllers.registry import controller_class, make_controller
from pamcore.gain_schedule import GainSchedule
from pamcore.motion import MotionLimits
from pamcore.plant import PlantParams, plant_preset
from pamcore.plant_file import plant_with_overrides
from pamcore.sim import simulate
from pamcore.trajectory import Trajectory

# over the motion limit's 30 deg/s: the spread over sensor-noise realisations of the predicted peak is
# under 2 deg/s (bench/bench_admission.py --seeds), so a run admitted at 33 stays within the 35 deg/s
# the issue allows (tests/app/services/test_admission.py)
SPEED_MARGIN_DEG_S = 3.0
# of the supervisor's following-error limit (40 deg by default, so 30 deg): a run predicted to trail by
# more would come within 10 deg of the trip that holds the arm mid-air; FF alone at 0 kg trails by 36 deg
ERROR_FRACTION = 0.75
SPEED_WINDOW_S = 0.05  # the supervisor's (Limits.speed_window_s)
RIG_PLANT = "rig-like"  # the model of a real rig, unless a plant file says better
PLANNED_PAYLOAD_TOLERANCE_KG = 0.5  # a plan is for the payload the run carries (the panel's readout's resolution)


@dataclass(frozen=True)
class Prediction:
    """What the model says a run will do, and whether that is admitted."""

    plant: str
    controller: str
    payload_kg: float
    peak_speed_deg_s: float  # the supervisor's 50-ms measure of the simulated angle
    peak_reference_rate_deg_s: float
    rms_error_deg: float
    max_error_deg: float
    speed_limit_deg_s: float  # what admission allows: the motion limit + SPEED_MARGIN_DEG_S
    error_limit_deg: float
    admitted: bool
    reason: str | None
    simulated_s: float
    elapsed_ms: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def window_speed(theta: np.ndarray, dt: float, window_s: float = SPEED_WINDOW_S) -> np.ndarray:
    """|theta(t) - theta(t - window)| / window at every tick with a full window [rad/s]."""
    n = max(1, int(round(window_s / dt)))
    if len(theta) <= n:
        return np.zeros(0)
    return np.abs(theta[n:] - theta[:-n]) / (n * dt)


class Admission:
    """Simulates a run on one plant model at the loop's step and judges it against the limits."""

    def __init__(
        self,
        plant: PlantParams,
        plant_name: str,
        dt: float,
        *,
        limits: MotionLimits | None = None,
        following_error_deg: float = 40.0,
    ) -> None:
        self.plant = plant
        self.plant_name = plant_name
        self.dt = dt
        limits = limits or MotionLimits()
        self.speed_limit_deg_s = math.degrees(limits.max_rate_rad_s) + SPEED_MARGIN_DEG_S
        self.error_limit_deg = ERROR_FRACTION * following_error_deg

    @classmethod
    def for_loop(cls, config: Any, dt: float) -> Admission:
        """The active plant model of a control process's configuration (app/control/proc/process.py
        LoopConfig): the simulated rig's preset with its plant file's overrides, or on a rig the
        rig-like preset."""
        following = float(getattr(getattr(config, "limits", None), "following_error_deg", 40.0))
        if getattr(config, "driver", "sim") == "sim":
            name = str(getattr(config, "plant", "paper-sim"))
            overrides = (getattr(config, "driver_options", None) or {}).get("sim_plant_overrides") or {}
            plant = plant_with_overrides(plant_preset(name), overrides)
            label = name + (" with its plant file" if overrides else "")
            return cls(plant, label, dt, following_error_deg=following)
        return cls(plant_preset(RIG_PLANT), RIG_PLANT, dt, following_error_deg=following)

    def predict(
        self,
        controller: str,
        gains: GainChanges,
        trajectory: Trajectory,
        payload_kg: float,
        schedule: GainSchedule | None = None,
    ) -> Prediction:
        started = time.perf_counter()
        tracker = self._controller(controller, gains, payload_kg, schedule)
        result = simulate(tracker, trajectory, payload_kg, plant=self.plant, dt=self.dt)
        speeds = window_speed(result.theta, self.dt)
        peak = math.degrees(float(np.max(speeds))) if len(speeds) else 0.0
        error = np.degrees(result.theta_desired - result.theta_measured)
        finite = error[np.isfinite(error)]
        rms = float(np.sqrt(np.mean(finite**2))) if len(finite) == len(error) and len(error) else math.inf
        worst = float(np.max(np.abs(finite))) if len(finite) == len(error) and len(error) else math.inf
        reference = math.degrees(float(np.max(np.abs(result.theta_desired[1:] - result.theta_desired[:-1])))) / self.dt
        reason = None
        what = f"{controller} at {payload_kg:g} kg on the {self.plant_name} model"
        if not (math.isfinite(peak) and peak <= self.speed_limit_deg_s):
            reason = (
                f"predicted peak speed {peak:.0f} deg/s ({what}) is over the {self.speed_limit_deg_s:.0f} deg/s "
                f"admitted (the motion limit + {SPEED_MARGIN_DEG_S:g}): slow the ramps, or plan the motion "
                "(kind planned) at a lower rate"
            )
        elif not worst <= self.error_limit_deg:
            reason = (
                f"predicted tracking error up to {worst:.0f} deg (RMS {rms:.1f}; {what}) is over the "
                f"{self.error_limit_deg:.0f} deg admitted ({ERROR_FRACTION:g} of the following-error trip)"
            )
        return Prediction(
            plant=self.plant_name,
            controller=controller,
            payload_kg=payload_kg,
            peak_speed_deg_s=peak,
            peak_reference_rate_deg_s=reference,
            rms_error_deg=rms,
            max_error_deg=worst,
            speed_limit_deg_s=self.speed_limit_deg_s,
            error_limit_deg=self.error_limit_deg,
            admitted=reason is None,
            reason=reason,
            simulated_s=trajectory.duration_s,
            elapsed_ms=(time.perf_counter() - started) * 1e3,
        )

    @staticmethod
    def _controller(name: str, gains: GainChanges, payload_kg: float, schedule: GainSchedule | None) -> Controller:
        # a scheduled run starts on its schedule's gains at the typed payload (app/control/proc/adaptive.py)
        if schedule is not None:
            return controller_class(name)(schedule.at(payload_kg))
        return make_controller(name, gains)


def admit(admission: Admission, spec: RunCreate, schedule: GainSchedule | None) -> Prediction:
    """The run's prediction, or Invalid (422) naming the trajectory with the prediction in its ctx."""
    trajectory = spec.trajectory
    if (
        isinstance(trajectory, PlannedSpec)
        and abs(trajectory.payload_kg - spec.payload_kg) > PLANNED_PAYLOAD_TOLERANCE_KG
    ):
        raise Invalid(
            "trajectory.payload_kg",
            f"the motion is planned for {trajectory.payload_kg:g} kg and the run carries {spec.payload_kg:g} kg: "
            "plan it for the run's payload",
        )
    prediction = admission.predict(spec.controller, spec.gains, trajectory.to_pamcore(), spec.payload_kg, schedule)
    if not prediction.admitted:
        raise Invalid("trajectory", prediction.reason or "refused", {"prediction": prediction.as_dict()})
    return prediction
