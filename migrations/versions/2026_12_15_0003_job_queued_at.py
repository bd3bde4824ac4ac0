"""job.queued_at: when a job's message was last sent, so that a lost one is sent again

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15 01:40:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("job", schema=None) as batch_op:
        batch_op.add_column(sa.Column("queued_at", sa.DateTime(timezone=False), nullable=True))
    op.execute("UPDATE job SET queued_at = created_at")


def downgrade() -> None:
    with op.batch_alter_table("job", schema=None) as batch_op:
        batch_op.drop_column("queued_at")
