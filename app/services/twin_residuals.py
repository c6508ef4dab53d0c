"""The twin's residual on the run list (issue 21 item 4): each completed run's open-loop replay on the chosen
model (the newest stored model with a fit, else paper-sim: ReplayService.latest_model), its angle RMS
stored in `runs.twin_residual_deg` with the model in `runs.twin_model`, so that a drifting rig stands
out in `GET /api/runs` without a replay per request. When another model becomes the chosen one (a fit
ends), the stored runs' residuals are computed again on it, newest first; until then each keeps the
figure of the model its `twin_model` names.

The replay is the one `GET /api/runs/{id}/twin` answers with (ReplayService.twin), run on a thread of the
web process at the process's own priority (a thread niced below the others stalled every request: it was
descheduled while it held the GIL, the requests waiting on it for 30 s and more beside two busy cores), its
replays outside the GIL (pamcore/replay.py): never in the control process (whose tick it would share a core with at
normal priority) and never in a route, and never while a run is in progress (`busy`): its replays would take
the web process's GIL from the e-stop's and the telemetry's paths then. The thread takes the newest completed
run without a residual, so a run that just ended is next; runs recorded before this existed are filled in
after, newest first; then the newest run whose residual is of another model than the chosen one.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from sqlalchemy import ColumnElement, or_, select
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from app.db import models as m
from app.services.errors import Conflict, Invalid, NotFound
from app.services.replay import ReplayService

log = logging.getLogger(__name__)
IDLE_S = 2.0  # between looks for a run to do when there was none


class TwinResiduals:
    def __init__(
        self,
        sessions: sessionmaker[Session],
        dt: float,
        idle_s: float = IDLE_S,
        busy: Callable[[], bool] = lambda: False,
        replays: ReplayService | None = None,
    ) -> None:
        self.sessions = sessions
        self.busy = busy
        self.replays = replays if replays is not None else ReplayService(sessions, dt)
        self.idle_s = idle_s
        self.skipped: set[int] = set()  # runs without a twin (no samples, too short): not tried again
        self._model: tuple[str, int | None] | None = None  # the chosen model skipped was found with
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pamlab-twin-residuals", daemon=True)

    @property
    def started(self) -> bool:
        return self._thread.ident is not None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(30.0)

    def _pending(self, model: tuple[str, int | None]) -> int | None:
        """The newest completed run without a residual, else the newest whose residual is of another model."""
        done = (m.Run.status == "completed", m.Run.sample_count > 0)
        skipped = (m.Run.id.not_in(self.skipped),) if self.skipped else ()
        with self.sessions() as session:
            for which in (m.Run.twin_residual_deg.is_(None), _of_another(model)):
                query = select(m.Run.id).where(*done, *skipped, which).order_by(m.Run.id.desc()).limit(1)
                run_id = session.scalars(query).first()
                if run_id is not None:
                    return run_id
        return None

    def compute(self, run_id: int, model: tuple[str, int | None] | None = None) -> dict[str, Any] | None:
        """Replay one run on the model (default the chosen one) and store its residual; None (and the run
        skipped from then on) when the run has no twin."""
        name, version = model or self.replays.latest_model()
        try:
            twin = self.replays.twin(run_id, name, version, "open", every=1000)
        except (Conflict, NotFound, Invalid, ValueError, FloatingPointError) as exc:
            log.info("run %s has no twin residual: %s", run_id, exc)
            self.skipped.add(run_id)
            return None
        residual = twin["angle_rms_deg"]
        which = {"name": twin["model"]["name"], "version": twin["model"]["version"]}
        with self.sessions.begin() as session:
            run = session.get(m.Run, run_id)
            if run is None:
                return None
            run.twin_residual_deg = residual
            run.twin_model = which
        if residual is None:
            self.skipped.add(run_id)  # no finite sample to score: stored as not computed, not tried again
        return {"run_id": run_id, "twin_residual_deg": residual, "twin_model": which}

    def step(self) -> dict[str, Any] | None:
        """Compute the newest pending run's residual; None when there is none, or a run is in progress."""
        if self.busy():
            return None
        model = self.replays.latest_model()
        if model != self._model:  # a run without a twin on one model may have one on the next
            self.skipped.clear()
            self._model = model
        run_id = self._pending(model)
        return self.compute(run_id, model) if run_id is not None else None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                done = self.step()
            except SQLAlchemyError as exc:  # the database is away: look again later
                log.warning("twin residual: %s", exc)
                done = None
            if done is None:
                self._wake.wait(self.idle_s)
                self._wake.clear()


def _of_another(model: tuple[str, int | None]) -> ColumnElement[bool]:
    """runs.twin_model names another model than (name, version) (a preset's version is null)."""
    name, version = model
    stored_name = m.Run.twin_model["name"].as_string()
    stored_version = m.Run.twin_model["version"].as_integer()
    other_version = (
        stored_version.is_not(None) if version is None else or_(stored_version.is_(None), stored_version != version)
    )
    return or_(stored_name.is_(None), stored_name != name, other_version)
