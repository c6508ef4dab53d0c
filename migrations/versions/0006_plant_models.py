"""Plant models as data (issue 21): `plant_models`, each a version of a named model fitted to recorded runs,
and `runs.source_run_id`, the recorded run a replay (a simulated run) was made from.

Revision ID: 0006
Revises: 0005
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

TS = sa.DateTime(timezone=True)


def upgrade() -> None:
    op.create_table(
        "plant_models",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("version", sa.Integer, nullable=False),
        sa.Column("base", sa.String(32), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("error", sa.Text, nullable=True),
        sa.Column("requested", sa.JSON, nullable=False),
        sa.Column("runs", sa.JSON, nullable=False),
        sa.Column("overrides", sa.JSON, nullable=True),
        sa.Column("parameters", sa.JSON, nullable=True),
        sa.Column("intervals", sa.JSON, nullable=True),
        sa.Column("identifiable", sa.JSON, nullable=True),
        sa.Column("fit", sa.JSON, nullable=True),
        sa.Column("evaluations", sa.Integer, nullable=True),
        sa.Column("elapsed_s", sa.Float, nullable=True),
        sa.Column("ran_on", sa.String(16), nullable=True),
        sa.Column("created_by", sa.String(64), nullable=False),
        sa.Column("created_at", TS, nullable=False),
        sa.Column("started_at", TS, nullable=True),
        sa.Column("ended_at", TS, nullable=True),
        sa.UniqueConstraint("name", "version", name="uq_plant_models_name_version"),
    )
    op.create_index("ix_plant_models_name", "plant_models", ["name"])
    op.create_index("ix_plant_models_status", "plant_models", ["status"])
    # an ADD COLUMN in both backends, never a rebuilt runs table (its rows, and its children's cascades,
    # stay as they are): SQLite takes the REFERENCES clause inline on a column that defaults to NULL. No
    # ON DELETE: runs are not deleted once they have samples (a refused start's row is, which no replay names)
    if op.get_bind().dialect.name == "sqlite":
        op.execute("ALTER TABLE runs ADD COLUMN source_run_id INTEGER REFERENCES runs (id)")
    else:
        source = sa.ForeignKey("runs.id", name="fk_runs_source_run_id")
        op.add_column("runs", sa.Column("source_run_id", sa.Integer, source, nullable=True))
    op.create_index("ix_runs_source_run_id", "runs", ["source_run_id"])


def downgrade() -> None:
    op.drop_index("ix_runs_source_run_id", "runs")
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("source_run_id")
    op.drop_index("ix_plant_models_status", "plant_models")
    op.drop_index("ix_plant_models_name", "plant_models")
    op.drop_table("plant_models")
