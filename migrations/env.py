"""Alembic environment: runs the migrations against the URL pamlab passes in."""

from alembic import context
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, create_engine, inspect, text

from app.db.models import Base

target_metadata = Base.metadata
# pamlab's revision has a table of its own: `alembic_version` is where Optuna's RDB storage keeps its
# schema's revision (its studies live in the same database), and it refuses a table that holds another's
VERSION_TABLE = "pamlab_alembic_version"


def _adopt_shared_version_table(connection: Connection) -> None:
    """A database migrated before pamlab had its own version table kept pamlab's revision in
    `alembic_version`: move it over, leaving that table to Optuna (which stamps its own on first use)."""
    tables = inspect(connection).get_table_names()
    if VERSION_TABLE in tables or "alembic_version" not in tables:
        return
    ours = {s.revision for s in ScriptDirectory.from_config(context.config).walk_revisions()}
    found = [row[0] for row in connection.execute(text("SELECT version_num FROM alembic_version"))]
    mine = [v for v in found if v in ours]
    if not mine:
        return
    connection.execute(
        text(
            f"CREATE TABLE {VERSION_TABLE} (version_num VARCHAR(32) NOT NULL, "
            f"CONSTRAINT {VERSION_TABLE}_pkc PRIMARY KEY (version_num))"
        )
    )
    for version in mine:
        connection.execute(text(f"INSERT INTO {VERSION_TABLE} (version_num) VALUES (:v)"), {"v": version})
        connection.execute(text("DELETE FROM alembic_version WHERE version_num = :v"), {"v": version})


def run_migrations() -> None:
    url = context.config.get_main_option("sqlalchemy.url")
    if context.is_offline_mode():
        context.configure(url=url, target_metadata=target_metadata, literal_binds=True, version_table=VERSION_TABLE)
        with context.begin_transaction():
            context.run_migrations()
        return
    engine = create_engine(url)
    with engine.connect() as connection:
        with connection.begin():
            _adopt_shared_version_table(connection)
        context.configure(connection=connection, target_metadata=target_metadata, version_table=VERSION_TABLE)
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()


run_migrations()
