"""A run's payload options: whether it fed the online payload estimate to the model, and the gain schedule
it named (name and version), so its record says how its gains and model payload were chosen.

Revision ID: 0004
Revises: 0003_tuning
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003_tuning"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("feed_payload_estimate", sa.Boolean, nullable=False, server_default=sa.false()))
        batch.add_column(sa.Column("schedule", sa.JSON, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("schedule")
        batch.drop_column("feed_payload_estimate")
