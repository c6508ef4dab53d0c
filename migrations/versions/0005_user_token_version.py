"""Sessions a user can end: each user's token version (in every token, raised by a password or role change
and by "sign out everywhere"), and user ids that are never reused (SQLite's AUTOINCREMENT), so that a token
of a removed user never passes for a new user of the same name.

Revision ID: 0005
Revises: 0004
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    column = sa.Column("token_version", sa.Integer, nullable=False, server_default="0")
    if op.get_bind().dialect.name == "sqlite":
        # AUTOINCREMENT is a property of the table in SQLite: the table is built anew, rows and ids kept
        with op.batch_alter_table("users", recreate="always", table_kwargs={"sqlite_autoincrement": True}) as batch:
            batch.add_column(column)
    else:
        op.add_column("users", column)  # PostgreSQL's sequences never hand out an id twice


def downgrade() -> None:
    with op.batch_alter_table("users") as batch:
        batch.drop_column("token_version")
