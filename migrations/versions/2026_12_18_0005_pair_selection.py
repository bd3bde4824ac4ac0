"""batch.pair_selection and uniform_share, pair.selection_score and selected_uniformly: how a
train batch's pairs were chosen (uniformly, or by the parent RM's disagreement or entropy)

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-18 12:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Existing batches were all drawn uniformly: the server default says so for their rows.
    with op.batch_alter_table("batch", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("pair_selection", sa.String(length=16), server_default="uniform", nullable=False)
        )
        batch_op.add_column(sa.Column("uniform_share", sa.Float(), nullable=True))
    with op.batch_alter_table("pair", schema=None) as batch_op:
        batch_op.add_column(sa.Column("selection_score", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("selected_uniformly", sa.Boolean(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("pair", schema=None) as batch_op:
        batch_op.drop_column("selected_uniformly")
        batch_op.drop_column("selection_score")
    with op.batch_alter_table("batch", schema=None) as batch_op:
        batch_op.drop_column("uniform_share")
        batch_op.drop_column("pair_selection")
