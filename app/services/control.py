"""Operator commands to the control process: each one audited, acknowledged, or refused with a reason."""

from __future__ import annotations

import asyncio
import logging
import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.control.shared import commands as c
from app.control.shared.ring import INDEX
from app.control.shared.safety import State
from app.control.web.client import ControlClient, ControlUnavailable
from app.services.admission import Admission
from app.services.admission_ramps import admit_move
from app.services.audit import AuditLog
from app.services.errors import Conflict, Invalid
from app.services.telemetry import TelemetryPump
from pamcore.controllers.gains import GainChanges, with_changes
from pamcore.controllers.registry import controller_class, gains_schema
from pamcore.params import ParameterError
from pamcore.plant import nominal_model
from pamcore.statics import hold_pressure

log = logging.getLogger("pamlab.service")
ESTOP_TIMEOUT_S = 2.0
PENDING_REASON = "the control process's reason for this state is on its way"
HOLDING_MARGIN = 0.95  # of supply pressure: above this the rig cannot hold the payload at that angle


def check_holdable(angle_rad: float, payload_kg: float, field: str = "payload_kg") -> None:
    """Refuse a motion that takes the payload where the supply cannot hold it (runs and moves alike)."""
    model = nominal_model()
    needed = hold_pressure(model, angle_rad, payload_kg)
    if needed > HOLDING_MARGIN * model.valve.supply_gauge_pa:
        raise Invalid(
            field,
            f"{payload_kg:g} kg at {math.degrees(angle_rad):.0f} deg needs "
            f"{needed / 1e3:.0f} kPa, beyond what the supply can hold",
        )


def check_gains(controller: str, gains: GainChanges, field_prefix: str = "gains") -> None:
    """Refuse unknown or out-of-bounds gains before anything reaches the control process."""
    try:
        cls = controller_class(controller)
    except KeyError as exc:
        raise Invalid("controller", str(exc)) from None
    try:
        with_changes(cls.gains_type(), gains)
    except ParameterError as exc:
        raise Invalid(f"{field_prefix}.{exc.field}", exc.reason) from None


@dataclass
class ControllerView:
    """The controller the control process last reported as applied."""

    name: str = ""
    gains: dict[str, float | None] = field(default_factory=dict)
    seq: int = 0


class ControlService:
    def __init__(
        self,
        client: ControlClient,
        pump: TelemetryPump,
        sessions: sessionmaker[Session],
        rest_angle_deg: float,
        viser_port: int = 0,
        audit: AuditLog | None = None,
    ) -> None:
        self.viser_port = viser_port
        self.client = client
        self.pump = pump
        self.sessions = sessions
        self.audit = audit or AuditLog(sessions)
        self.rest_angle_deg = rest_angle_deg
        self.controller = ControllerView()
        self.state_reason = ""
        # the state that reason was given for: status reads the state from the ring at once, and the
        # state event with its reason may reach this process a moment later
        self.reason_for_state: str | None = None
        self.driver_info: dict[str, Any] = {}
        self.positioning_run: int | None = None  # a run the loop is bringing the arm to the start of
        self._lock = threading.Lock()
        self._admission: Admission | None = None

    @property
    def admission(self) -> Admission:
        """The simulation a move is admitted by (app/services/admission_ramps.py), on the active plant model."""
        if self._admission is None:
            self._admission = Admission.for_loop(self.client.config, 1.0 / float(self.client.config.rate_hz))
        return self._admission

    @admission.setter
    def admission(self, admission: Admission) -> None:
        self._admission = admission

    def newest_angle_deg(self) -> float:
        """The arm's newest measured angle [deg] (NaN before the first sample)."""
        row = self.pump.newest()
        return math.degrees(float(row[INDEX["theta"]])) if row is not None else math.nan

    def on_message(self, message: c.Ack | c.Event) -> None:
        with self._lock:
            if isinstance(message, c.Ack):
                self.controller.seq = max(self.controller.seq, message.seq)
                applied = message.applied
                if message.ok and "positioning" in applied:
                    self.positioning_run = applied.get("run_id")
            elif message.kind == c.EventKind.STATE:
                self.state_reason = str(message.data.get("reason", ""))
                self.reason_for_state = str(message.data.get("new"))
                log.log(
                    logging.WARNING if message.data.get("new") in ("HOLD", "ESTOP", "FAULT") else logging.INFO,
                    "state %s -> %s: %s (%s)",
                    message.data.get("old"),
                    message.data.get("new"),
                    self.state_reason,
                    message.actor,
                )
                return
            elif message.kind == c.EventKind.DRIVER_INFO:
                self.driver_info = message.data
                return
            elif message.kind == c.EventKind.RUN_ENDED:
                if message.run_id == self.positioning_run:
                    self.positioning_run = None
                return
            elif message.kind in (c.EventKind.CONTROL_LOST, c.EventKind.CONTROL_RESTARTED):
                self.state_reason = str(message.data.get("reason", ""))
                self.reason_for_state = None
                log.error("%s: %s", message.kind, self.state_reason)
                return
            elif message.kind in (c.EventKind.READY, c.EventKind.RUN_STARTED):
                if message.kind == c.EventKind.READY:  # a (re)started control process: its driver, not the last one's
                    self.driver_info = dict(message.data.get("driver") or {})
                if message.run_id is not None and message.run_id == self.positioning_run:
                    self.positioning_run = None
                applied = {"controller": message.data.get("controller"), "gains": message.data.get("gains")}
            else:
                return
            if applied.get("controller"):
                self.controller.name = applied["controller"]
                self.controller.gains = dict(applied["gains"])

    # -- commands -------------------------------------------------------------------------------------
    def command(
        self, user: Principal, action: str, request: dict[str, Any], command: c.Command, field: str = "gains"
    ) -> c.Ack:
        """Send one command; audit it with its outcome; a refusal in this state is a Conflict, one of the
        request's values (`field`) an Invalid."""
        try:
            ack = self.client.send(command)
        except Exception as exc:
            self._audit(user, action, request, "error", str(exc))
            raise
        if ack.ok:
            self._audit(user, action, request, "applied", f"seq {ack.seq} at tick {ack.tick}")
            self.pump.wait_for_tick(ack.tick)  # what a client reads next already shows the command
            return ack
        self._audit(user, action, request, "refused", ack.error)
        if ack.code == c.RefusalCode.INVALID:
            raise Invalid(field, ack.error or "refused")
        raise Conflict(ack.error or "refused in this state")

    def audit_invalid(self, user: Principal, action: str, request: dict[str, Any], error: Invalid) -> None:
        self._audit(user, action, request, "invalid", str(error))

    def _audit(self, user: Principal, action: str, request: dict[str, Any], outcome: str, detail: str | None) -> None:
        log.info("%s by %s: %s%s", action, user.username, outcome, f" ({detail})" if detail else "")
        self.audit.now(user.username, action, request, outcome, detail)

    def set_controller(self, user: Principal, controller: str, gains: GainChanges) -> c.Ack:
        request = {"controller": controller, "gains": gains}
        self._checked(user, "set_controller", request, lambda: check_gains(controller, gains))
        return self.command(user, "set_controller", request, c.SetController(controller, gains, user.username))

    def patch_gains(self, user: Principal, gains: GainChanges) -> c.Ack:
        request = {"gains": gains}
        self._checked(user, "set_gains", request, lambda: self._check_active_gains(gains))
        return self.command(user, "set_gains", request, c.SetGains(gains, user.username))

    def _check_active_gains(self, gains: GainChanges) -> None:
        with self._lock:
            name, current = self.controller.name, dict(self.controller.gains)
        unknown = set(gains) - set(current)
        if unknown:
            # the schema took them as the gains of another controller: valid, but not for the active one
            raise Conflict(f"{', '.join(sorted(unknown))}: not a gain of {name}, the active controller")
        check_gains(name, {**current, **gains})

    def _checked(self, user: Principal, action: str, request: dict[str, Any], check: Any) -> None:
        try:
            check()
        except Invalid as exc:
            self.audit_invalid(user, action, request, exc)
            raise
        except Conflict as exc:
            self._audit(user, action, request, "refused", str(exc))
            raise

    async def estop(self, user: Principal) -> c.Ack:
        """E-stop on its own lane: no database before it reaches the loop, no worker thread to wait for;
        the audit row follows."""
        try:
            _, future = self.client.submit(c.EStop(user.username))
            ack = await asyncio.wait_for(asyncio.wrap_future(future), ESTOP_TIMEOUT_S)
        except (ControlUnavailable, TimeoutError) as exc:
            detail = str(exc) or "the control process did not acknowledge in time"
            self.audit.later(user.username, "estop", {}, "error", detail)
            log.error("estop by %s failed: %s", user.username, detail)
            raise ControlUnavailable(detail) from None
        self.audit.later(user.username, "estop", {}, "applied", f"seq {ack.seq} at tick {ack.tick}")
        log.warning("estop by %s applied at tick %s", user.username, ack.tick)
        return ack

    def hold(self, reason: str) -> c.Ack:
        """The web process's own supervision (operator presence) asks the loop to hold."""
        return self.client.send(c.Hold(reason))

    def reset(self, user: Principal) -> c.Ack:
        return self.command(user, "reset", {}, c.Reset(user.username))

    def lower(self, user: Principal, target_deg: float | None, rate_deg_s: float) -> c.Ack:
        target = self.rest_angle_deg if target_deg is None else target_deg
        request = {"target_angle_deg": target, "rate_deg_s": rate_deg_s}
        return self.command(
            user, "lower", request, c.Lower(math.radians(target), math.radians(rate_deg_s), user.username), "rate_deg_s"
        )

    def move(self, user: Principal, angle_deg: float, rate_deg_s: float) -> c.Ack:
        """Move the arm to an angle, up or down, at a limited rate: admitted as a run is (the supply must hold
        what the rig says is on the arm there; the loop checks the ramp against the motion limits)."""
        request = {"angle_deg": angle_deg, "rate_deg_s": rate_deg_s}
        row = self.pump.newest()
        payload = float(row[INDEX["payload_kg"]]) if row is not None else math.nan
        if math.isfinite(payload):
            self._checked(user, "move", request, lambda: check_holdable(math.radians(angle_deg), payload, "angle_deg"))
        theta_deg = math.degrees(float(row[INDEX["theta"]])) if row is not None else math.nan
        if math.isfinite(payload) and math.isfinite(theta_deg) and math.isfinite(rate_deg_s) and rate_deg_s > 0:
            # simulated from where the arm is, as a run is (the loop refuses a move it cannot read for)
            self._checked(
                user,
                "move",
                request,
                lambda: admit_move(self.admission, theta_deg, angle_deg, rate_deg_s, payload),
            )
        command = c.Move(math.radians(angle_deg), math.radians(rate_deg_s), user.username)
        return self.command(user, "move", request, command, "rate_deg_s")

    def sim_payload(self, user: Principal, payload_kg: float, ramp_s: float) -> c.Ack:
        request = {"payload_kg": payload_kg, "ramp_s": ramp_s}
        return self.command(user, "sim_payload", request, c.SimPayload(payload_kg, ramp_s, user.username))

    def stop_run(self, user: Principal, run_id: int) -> c.Ack:
        if self.current_run() != run_id and self.positioning_run != run_id:
            raise Conflict(f"run {run_id} is not the run in progress")
        return self.command(user, "stop_run", {"run_id": run_id}, c.StopRun(user.username))

    # -- status ---------------------------------------------------------------------------------------
    def state(self, row: np.ndarray | None = None) -> State:
        if not self.client.alive:
            return State.FAULT  # not the last state the dead process reported
        row = self.pump.newest() if row is None else row
        return State(int(row[INDEX["state"]])) if row is not None else State.IDLE

    def current_run(self, row: np.ndarray | None = None) -> int | None:
        row = self.pump.newest() if row is None else row
        if row is None or not self.client.alive or row[INDEX["run_id"]] <= 0:
            return None
        return int(row[INDEX["run_id"]])

    def status(self) -> dict[str, Any]:
        row = self.pump.newest()
        with self._lock:
            view = ControllerView(self.controller.name, dict(self.controller.gains), self.controller.seq)

        def value(name: str, scale: float = 1.0) -> float | None:
            if row is None or not math.isfinite(row[INDEX[name]]):
                return None
            return float(row[INDEX[name]]) * scale

        down = self.client.unavailable_reason()
        state = self.state(row).name
        reason = self.state_reason
        if self.reason_for_state not in (None, state):
            reason = PENDING_REASON  # not the reason of the state before
        return {
            "state": state,
            "reason": down if down is not None else reason,
            "controller": view.name,
            "gains": view.gains,
            "seq": int(row[INDEX["seq"]]) if row is not None else view.seq,
            "loop_health": self.pump.health(),
            "driver": self.driver_info or self.client.ready_info.get("driver", {}),
            "control_alive": self.client.alive,
            "control_pid": self.client.ready_info.get("pid") if self.client.alive else None,
            "current_run": self.current_run(row),
            "angle_deg": value("theta", 180.0 / math.pi),
            "pressure_kpa": value("pressure", 1e-3),
            "payload_kg": value("payload_kg"),
            "telemetry_ring": self.client.ring.name,
            "viser_port": self.viser_port,
        }

    @staticmethod
    def controllers() -> list[dict[str, Any]]:
        out = []
        for name, gains in gains_schema().items():
            for info in gains.values():
                if info["default"] == math.inf:
                    info["default"] = None
            out.append({"name": name, "gains": gains})
        return out
