"""Tuning: jobs, every evaluated point, versioned payload-scheduled gains.

Revision ID: 0003_tuning
Revises: 0002

Optuna's own tables (studies, trials, ...) are created by Optuna's RDB storage on first use in the same
database (app.tuning.store.optuna_storage); they are not part of pamlab's migrations.
"""

import sqlalchemy as sa
from alembic import op

revision = "0003_tuning"
down_revision = "0002"
branch_labels = None
depends_on = None

TS = sa.DateTime(timezone=True)


def upgrade() -> None:
    op.create_table(
        "tuning_jobs",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("created_at", TS, nullable=False),
        sa.Column("started_at", TS, nullable=True),
        sa.Column("ended_at", TS, nullable=True),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("status_reason", sa.Text, nullable=True),
        sa.Column("operator", sa.String(64), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("controller", sa.String(16), nullable=False),
        sa.Column("spec", sa.JSON, nullable=False),
        sa.Column("points_total", sa.Integer, nullable=False),
        sa.Column("points_done", sa.Integer, nullable=False),
        sa.Column("elapsed_s", sa.Float, nullable=True),
        sa.Column("study_name", sa.String(64), nullable=True),
        sa.Column("result", sa.JSON, nullable=True),
    )
    op.create_index("ix_tuning_jobs_status", "tuning_jobs", ["status"])
    op.create_table(
        "tuning_points",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("job_id", sa.Integer, sa.ForeignKey("tuning_jobs.id", ondelete="CASCADE"), nullable=False),
        sa.Column("idx", sa.Integer, nullable=False),
        sa.Column("candidate", sa.Integer, nullable=False),
        sa.Column("trial", sa.Integer, nullable=True),
        sa.Column("gains", sa.JSON, nullable=False),
        sa.Column("payload_kg", sa.Float, nullable=False),
        sa.Column("draw", sa.Integer, nullable=True),
        sa.Column("plant", sa.JSON, nullable=True),
        sa.Column("nu", sa.Float, nullable=True),
        sa.Column("omega", sa.Float, nullable=True),
        sa.Column("j", sa.Float, nullable=True),
        sa.Column("rms_error_deg", sa.Float, nullable=True),
        sa.Column("max_error_deg", sa.Float, nullable=True),
    )
    op.create_index("ix_tuning_points_job_idx", "tuning_points", ["job_id", "idx"], unique=True)
    op.create_table(
        "gain_schedules",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("version", sa.Integer, nullable=False),
        sa.Column("controller", sa.String(16), nullable=False),
        sa.Column("points", sa.JSON, nullable=False),
        sa.Column("source_job_id", sa.Integer, sa.ForeignKey("tuning_jobs.id", ondelete="SET NULL"), nullable=True),
        sa.Column("created_by", sa.String(64), nullable=False),
        sa.Column("created_at", TS, nullable=False),
        sa.UniqueConstraint("name", "version", name="uq_gain_schedules_name_version"),
    )


def downgrade() -> None:
    for table in ("gain_schedules", "tuning_points", "tuning_jobs"):
        op.drop_table(table)
