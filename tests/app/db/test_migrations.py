from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

import app.db.plant_models
import app.db.tuning  # noqa: F401 - its tables are in Base's metadata only once imported
from app.db.engine import make_engine, migrate
from app.db.models import Base


def test_migrations_build_exactly_the_models(database_url):
    migrate(database_url)
    migrate(database_url)  # idempotent at head
    engine = make_engine(database_url)
    try:
        with engine.connect() as connection:
            # pamlab's revision table (migrations/env.py), left out of the comparison as alembic's own is
            context = MigrationContext.configure(connection, opts={"version_table": "pamlab_alembic_version"})
            assert compare_metadata(context, Base.metadata) == []
    finally:
        engine.dispose()
