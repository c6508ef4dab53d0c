"""The twin's residual on every run (issue 21 item 4): `runs.twin_residual_deg`, the open-loop replay's angle
RMS of the model named in `runs.twin_model` ({"name", "version"}), computed once after the run ended
(app/services/twin_residuals.py); NULL until then.

Revision ID: 0007
Revises: 0006
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # plain ADD COLUMNs, nullable: the runs table is not rebuilt, its rows keep NULL (not computed yet)
    op.add_column("runs", sa.Column("twin_residual_deg", sa.Float, nullable=True))
    op.add_column("runs", sa.Column("twin_model", sa.JSON, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("twin_model")
        batch.drop_column("twin_residual_deg")
