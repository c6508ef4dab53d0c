"""Named gain presets, each change audited."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.db import models as m
from app.services import audit
from app.services.errors import Invalid, NotFound
from pamcore.controllers.gains import GainChanges


class PresetService:
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions

    def save(self, user: Principal, name: str, controller: str, gains: GainChanges) -> dict[str, Any]:
        from app.services.control import check_gains

        request = {"name": name, "controller": controller, "gains": gains}
        try:
            check_gains(controller, gains)
        except Invalid as exc:
            audit.record(self.sessions, user.username, "save_preset", request, "invalid", str(exc))
            raise
        stored = dict(gains)
        with self.sessions.begin() as session:
            preset = session.scalar(select(m.Preset).where(m.Preset.name == name))
            if preset is None:
                preset = m.Preset(name=name, controller=controller, gains=stored, created_by=user.username)
                session.add(preset)
            else:
                preset.controller, preset.gains, preset.created_by = controller, stored, user.username
            session.flush()
            entry = m.AuditEntry(actor=user.username, action="save_preset", request=request, outcome="applied")
            entry.detail = f"id {preset.id}"
            session.add(entry)
            return self._out(preset)

    def all(self) -> list[dict[str, Any]]:
        with self.sessions() as session:
            return [self._out(p) for p in session.scalars(select(m.Preset).order_by(m.Preset.name))]

    def get(self, preset_id: int) -> dict[str, Any]:
        with self.sessions() as session:
            preset = session.get(m.Preset, preset_id)
            if preset is None:
                raise NotFound(f"preset {preset_id}")
            return self._out(preset)

    def delete(self, user: Principal, preset_id: int) -> None:
        request = {"id": preset_id}
        with self.sessions.begin() as session:
            preset = session.get(m.Preset, preset_id)
            if preset is not None:
                session.delete(preset)
                session.add(
                    m.AuditEntry(actor=user.username, action="delete_preset", request=request, outcome="applied")
                )
        if preset is None:
            audit.record(self.sessions, user.username, "delete_preset", request, "refused", "no such preset")
            raise NotFound(f"preset {preset_id}")

    @staticmethod
    def _out(p: m.Preset) -> dict[str, Any]:
        return {
            "id": p.id,
            "name": p.name,
            "controller": p.controller,
            "gains": p.gains,
            "created_by": p.created_by,
            "created_at": p.created_at,
        }
