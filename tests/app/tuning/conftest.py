from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from app.db.engine import make_engine, migrate, session_factory
from app.tuning.store import TuningStore

SHORT = {
    "kind": "lift-hold-return",
    "rest_s": 0.5,
    "lift_s": 1.5,
    "hold_s": 0.5,
    "return_s": 1.5,
    "final_rest_s": 0.5,
    "hold_angle_deg": 40.0,
}


@pytest.fixture
def db_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'tuning.db'}"


@pytest.fixture
def sessions(db_url: str) -> Iterator[sessionmaker[Session]]:
    migrate(db_url)
    engine = make_engine(db_url)
    yield session_factory(engine)
    engine.dispose()


@pytest.fixture
def store(sessions: sessionmaker[Session]) -> TuningStore:
    return TuningStore(sessions)
