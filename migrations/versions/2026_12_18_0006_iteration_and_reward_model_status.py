"""iteration.status and reward_model.status: the CHECK constraints of their enums (IterationStatus,
RewardModelStatus), stored like job.status (VARCHAR(32) plus CHECK, no native PostgreSQL enum)

The columns already are VARCHAR(32): only the constraints are new. Existing rows are checked first:
a status outside the enum stops the upgrade with the rows named, and nothing is changed.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-18 15:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

STATUSES = {
    "iteration": ("iteration_status", ("created", "running", "done", "failed", "cancelled")),
    "reward_model": ("reward_model_status", ("created", "training", "ready", "failed")),
}
"""Table: (the enum's name, its values as of this revision). The constraints are named as the
models' metadata names them (``ck_<table>_<enum name>``, like ``ck_job_job_status``)."""


def _constraint(table: str) -> str:
    return op.f(f"ck_{table}_{STATUSES[table][0]}")


def _check_existing_rows() -> None:
    bind = op.get_bind()
    problems = []
    for table, (_, values) in STATUSES.items():
        status = sa.column("status", sa.String())
        query = (
            sa.select(status, sa.func.count(), sa.func.min(sa.column("id", sa.Integer())))
            .select_from(sa.table(table))
            .where(sa.or_(status.is_(None), status.not_in(values)))
            .group_by(status)
            .order_by(status)
        )
        for value, count, first_id in bind.execute(query):
            problems.append(f"{table}: {count} row(s) with status {value!r} (first id {first_id})")
    if problems:
        allowed = "; ".join(f"{table}: {', '.join(values)}" for table, (_, values) in STATUSES.items())
        raise RuntimeError(
            f"cannot add the status CHECK constraints: {'; '.join(problems)}. Allowed: {allowed}"
        )


def _sqlite_rebuild_guard() -> None:
    """SQLite cannot add a constraint to a table: batch mode rebuilds it (copy, DROP, rename), and
    the DROP of a table that other rows reference needs foreign keys off. ``migrations/env.py``
    turns them off for the engine it creates; a connection handed to Alembic must do the same."""
    bind = op.get_bind()
    if bind.dialect.name == "sqlite" and bind.exec_driver_sql("PRAGMA foreign_keys").scalar():
        raise RuntimeError(
            "revision 0006 rebuilds the iteration and reward_model tables on SQLite: run it with "
            "PRAGMA foreign_keys=OFF, set before the migration's transaction begins"
        )


def _no_broken_foreign_keys() -> None:
    """With the keys off during the rebuild, check them before this revision commits."""
    bind = op.get_bind()
    if bind.dialect.name == "sqlite":
        broken = bind.exec_driver_sql("PRAGMA foreign_key_check").all()
        if broken:
            raise RuntimeError(f"foreign keys broken after the rebuild (table, rowid, parent, fk): {broken}")


def upgrade() -> None:
    _check_existing_rows()
    _sqlite_rebuild_guard()
    for table, (_, values) in STATUSES.items():
        condition = "status IN (" + ", ".join(f"'{value}'" for value in values) + ")"
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.create_check_constraint(_constraint(table), condition)
    _no_broken_foreign_keys()


def downgrade() -> None:
    _sqlite_rebuild_guard()
    for table in reversed(STATUSES):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_constraint(_constraint(table), type_="check")
    _no_broken_foreign_keys()
