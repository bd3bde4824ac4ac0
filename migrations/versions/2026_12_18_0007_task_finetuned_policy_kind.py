"""policy.kind: the value ``task_finetuned`` (a policy fine-tuned on the task reward alone, the
paper's task-only baseline), added to the CHECK constraint of the ``policy_kind`` enum

Only the constraint changes; every stored kind stays valid. On SQLite the table is rebuilt in
batch mode (foreign keys off, as ``migrations/env.py`` runs SQLite migrations) and checked after.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-18 18:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

BEFORE = ("original", "rm_finetuned", "re_baseline", "kl_ablation", "external")
AFTER = (*BEFORE, "task_finetuned")
CONSTRAINT = "ck_policy_policy_kind"
"""The name the models' metadata gives the enum's constraint (``ck_<table>_<enum name>``)."""


def _condition(values: Sequence[str]) -> str:
    return "kind IN (" + ", ".join(f"'{value}'" for value in values) + ")"


def _sqlite_rebuild_guard() -> None:
    bind = op.get_bind()
    if bind.dialect.name == "sqlite" and bind.exec_driver_sql("PRAGMA foreign_keys").scalar():
        raise RuntimeError(
            "revision 0007 rebuilds the policy table on SQLite: run it with PRAGMA foreign_keys=OFF, "
            "set before the migration's transaction begins"
        )


def _no_broken_foreign_keys() -> None:
    bind = op.get_bind()
    if bind.dialect.name == "sqlite":
        broken = bind.exec_driver_sql("PRAGMA foreign_key_check").all()
        if broken:
            raise RuntimeError(f"foreign keys broken after the rebuild (table, rowid, parent, fk): {broken}")


def _replace_constraint(values: Sequence[str]) -> None:
    _sqlite_rebuild_guard()
    with op.batch_alter_table("policy", schema=None) as batch_op:
        batch_op.drop_constraint(op.f(CONSTRAINT), type_="check")
        batch_op.create_check_constraint(op.f(CONSTRAINT), _condition(values))
    _no_broken_foreign_keys()


def upgrade() -> None:
    _replace_constraint(AFTER)


def downgrade() -> None:
    kind = sa.column("kind", sa.String())
    count = (
        op.get_bind()
        .execute(sa.select(sa.func.count()).select_from(sa.table("policy")).where(kind == "task_finetuned"))
        .scalar()
    )
    if count:
        raise RuntimeError(
            f"cannot downgrade below 0007: {count} policy row(s) of kind 'task_finetuned' would break "
            "the old constraint"
        )
    _replace_constraint(BEFORE)
