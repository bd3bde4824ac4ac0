"""initial schema

Revision ID: 0001
Revises:
Create Date: 2026-12-14 16:42:40.915046
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

import server.db.base

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:

    op.create_table(
        "iteration",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("parent_id", sa.Integer(), nullable=True),
        sa.Column("status", sa.String(length=32), nullable=False),
        sa.Column("phase", sa.String(length=32), nullable=True),
        sa.Column(
            "config",
            sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
            nullable=False,
        ),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.Column("updated_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["parent_id"], ["iteration.id"], name=op.f("fk_iteration_parent_id_iteration")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_iteration")),
    )
    op.create_table(
        "user_account",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("username", sa.String(length=64), nullable=False),
        sa.Column("password_hash", sa.String(length=255), nullable=False),
        sa.Column(
            "role",
            sa.Enum("labeler", "admin", name="role", native_enum=False, create_constraint=True, length=32),
            nullable=False,
        ),
        sa.Column("active", sa.Boolean(), nullable=False),
        sa.Column(
            "profile",
            sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
            nullable=True,
        ),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_user_account")),
        sa.UniqueConstraint("username", name=op.f("uq_user_account_username")),
    )
    op.create_table(
        "batch",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("iteration_id", sa.Integer(), nullable=True),
        sa.Column(
            "purpose",
            sa.Enum(
                "train",
                "eval",
                "gold",
                name="batch_purpose",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("size", sa.Integer(), nullable=False),
        sa.Column("labels_per_pair", sa.Integer(), nullable=False),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["created_by_id"], ["user_account.id"], name=op.f("fk_batch_created_by_id_user_account")
        ),
        sa.ForeignKeyConstraint(
            ["iteration_id"], ["iteration.id"], name=op.f("fk_batch_iteration_id_iteration")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_batch")),
    )
    with op.batch_alter_table("batch", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_batch_iteration_id"), ["iteration_id"], unique=False)

    op.create_table(
        "job",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=64), nullable=False),
        sa.Column("target_id", sa.Integer(), nullable=True),
        sa.Column("iteration_id", sa.Integer(), nullable=True),
        sa.Column(
            "status",
            sa.Enum(
                "queued",
                "running",
                "succeeded",
                "failed",
                "cancelled",
                name="job_status",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("phase", sa.String(length=64), nullable=True),
        sa.Column("current", sa.Integer(), nullable=False),
        sa.Column("total", sa.Integer(), nullable=True),
        sa.Column("message", sa.Text(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("heartbeat_at", server.db.base.UTCDateTime(), nullable=True),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.Column("started_at", server.db.base.UTCDateTime(), nullable=True),
        sa.Column("finished_at", server.db.base.UTCDateTime(), nullable=True),
        sa.ForeignKeyConstraint(
            ["iteration_id"], ["iteration.id"], name=op.f("fk_job_iteration_id_iteration")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_job")),
    )
    with op.batch_alter_table("job", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_job_iteration_id"), ["iteration_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_job_kind"), ["kind"], unique=False)

    op.create_table(
        "policy",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("iteration_id", sa.Integer(), nullable=True),
        sa.Column("task", sa.String(length=64), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column(
            "kind",
            sa.Enum(
                "original",
                "rm_finetuned",
                "re_baseline",
                "kl_ablation",
                "external",
                name="policy_kind",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("name", sa.String(length=128), nullable=True),
        sa.Column("parent_id", sa.Integer(), nullable=True),
        sa.Column(
            "config",
            sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
            nullable=False,
        ),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["iteration_id"], ["iteration.id"], name=op.f("fk_policy_iteration_id_iteration")
        ),
        sa.ForeignKeyConstraint(["parent_id"], ["policy.id"], name=op.f("fk_policy_parent_id_policy")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_policy")),
    )
    with op.batch_alter_table("policy", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_policy_iteration_id"), ["iteration_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_policy_task"), ["task"], unique=False)

    op.create_table(
        "reward_model",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("iteration_id", sa.Integer(), nullable=True),
        sa.Column("parent_id", sa.Integer(), nullable=True),
        sa.Column("status", sa.String(length=32), nullable=False),
        sa.Column("path", sa.String(length=512), nullable=True),
        sa.Column(
            "config",
            sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
            nullable=False,
        ),
        sa.Column(
            "metrics",
            sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
            nullable=False,
        ),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["iteration_id"], ["iteration.id"], name=op.f("fk_reward_model_iteration_id_iteration")
        ),
        sa.ForeignKeyConstraint(
            ["parent_id"], ["reward_model.id"], name=op.f("fk_reward_model_parent_id_reward_model")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_reward_model")),
    )
    with op.batch_alter_table("reward_model", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_reward_model_iteration_id"), ["iteration_id"], unique=False)

    op.create_table(
        "checkpoint",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("policy_id", sa.Integer(), nullable=False),
        sa.Column("step", sa.Integer(), nullable=False),
        sa.Column("path", sa.String(length=512), nullable=False),
        sa.Column("success_rate", sa.Float(), nullable=True),
        sa.Column("kept", sa.Boolean(), nullable=False),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(["policy_id"], ["policy.id"], name=op.f("fk_checkpoint_policy_id_policy")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_checkpoint")),
        sa.UniqueConstraint("policy_id", "step", name=op.f("uq_checkpoint_policy_id_step")),
    )
    with op.batch_alter_table("checkpoint", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_checkpoint_policy_id"), ["policy_id"], unique=False)

    op.create_table(
        "training_metric",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("policy_id", sa.Integer(), nullable=True),
        sa.Column("reward_model_id", sa.Integer(), nullable=True),
        sa.Column("step", sa.Integer(), nullable=False),
        sa.Column(
            "values",
            sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
            nullable=False,
        ),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["policy_id"], ["policy.id"], name=op.f("fk_training_metric_policy_id_policy")
        ),
        sa.ForeignKeyConstraint(
            ["reward_model_id"],
            ["reward_model.id"],
            name=op.f("fk_training_metric_reward_model_id_reward_model"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_training_metric")),
    )
    with op.batch_alter_table("training_metric", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_training_metric_policy_id"), ["policy_id"], unique=False)

    op.create_table(
        "trajectory",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("task", sa.String(length=64), nullable=False),
        sa.Column("policy_id", sa.Integer(), nullable=True),
        sa.Column("checkpoint_id", sa.Integer(), nullable=True),
        sa.Column("seed", sa.Integer(), nullable=True),
        sa.Column("length", sa.Integer(), nullable=False),
        sa.Column("n_hands", sa.Integer(), nullable=False),
        sa.Column("success", sa.Boolean(), nullable=True),
        sa.Column("return", sa.Float(), nullable=True),
        sa.Column("npz_path", sa.String(length=512), nullable=False),
        sa.Column("video_path", sa.String(length=512), nullable=True),
        sa.Column("poster_path", sa.String(length=512), nullable=True),
        sa.Column(
            "video_status",
            sa.Enum(
                "none",
                "pending",
                "rendering",
                "ready",
                "failed",
                name="video_status",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["checkpoint_id"], ["checkpoint.id"], name=op.f("fk_trajectory_checkpoint_id_checkpoint")
        ),
        sa.ForeignKeyConstraint(["policy_id"], ["policy.id"], name=op.f("fk_trajectory_policy_id_policy")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trajectory")),
    )
    with op.batch_alter_table("trajectory", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_trajectory_checkpoint_id"), ["checkpoint_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_trajectory_policy_id"), ["policy_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_trajectory_task"), ["task"], unique=False)

    op.create_table(
        "pair",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("batch_id", sa.Integer(), nullable=False),
        sa.Column("task", sa.String(length=64), nullable=False),
        sa.Column("trajectory_a_id", sa.Integer(), nullable=False),
        sa.Column("trajectory_b_id", sa.Integer(), nullable=False),
        sa.Column("labels_wanted", sa.Integer(), nullable=False),
        sa.Column("labels_missing", sa.Integer(), nullable=False),
        sa.Column("gold_preferred_id", sa.Integer(), nullable=True),
        sa.Column("repeat_of_id", sa.Integer(), nullable=True),
        sa.Column("repeat_for_id", sa.Integer(), nullable=True),
        sa.Column("not_before", server.db.base.UTCDateTime(), nullable=True),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.CheckConstraint(
            "labels_missing >= 0 AND labels_missing <= labels_wanted",
            name=op.f("ck_pair_labels_missing_range"),
        ),
        sa.CheckConstraint("trajectory_a_id <> trajectory_b_id", name=op.f("ck_pair_distinct_trajectories")),
        sa.ForeignKeyConstraint(["batch_id"], ["batch.id"], name=op.f("fk_pair_batch_id_batch")),
        sa.ForeignKeyConstraint(
            ["gold_preferred_id"], ["trajectory.id"], name=op.f("fk_pair_gold_preferred_id_trajectory")
        ),
        sa.ForeignKeyConstraint(
            ["repeat_for_id"], ["user_account.id"], name=op.f("fk_pair_repeat_for_id_user_account")
        ),
        sa.ForeignKeyConstraint(["repeat_of_id"], ["pair.id"], name=op.f("fk_pair_repeat_of_id_pair")),
        sa.ForeignKeyConstraint(
            ["trajectory_a_id"], ["trajectory.id"], name=op.f("fk_pair_trajectory_a_id_trajectory")
        ),
        sa.ForeignKeyConstraint(
            ["trajectory_b_id"], ["trajectory.id"], name=op.f("fk_pair_trajectory_b_id_trajectory")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_pair")),
    )
    with op.batch_alter_table("pair", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_pair_batch_id"), ["batch_id"], unique=False)
        batch_op.create_index(
            "ix_pair_queue",
            ["labels_missing", "id"],
            unique=False,
            sqlite_where=sa.text("labels_missing > 0"),
            postgresql_where=sa.text("labels_missing > 0"),
        )

    op.create_table(
        "label",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("pair_id", sa.Integer(), nullable=False),
        sa.Column("labeler_id", sa.Integer(), nullable=False),
        sa.Column(
            "choice",
            sa.Enum(
                "left",
                "right",
                "not_sure",
                name="choice",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("left_trajectory_id", sa.Integer(), nullable=False),
        sa.Column("preferred_trajectory_id", sa.Integer(), nullable=True),
        sa.Column("watch_ms", sa.Integer(), nullable=True),
        sa.Column(
            "tags",
            sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
            nullable=False,
        ),
        sa.Column("client_token", sa.String(length=64), nullable=False),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["labeler_id"], ["user_account.id"], name=op.f("fk_label_labeler_id_user_account")
        ),
        sa.ForeignKeyConstraint(
            ["left_trajectory_id"], ["trajectory.id"], name=op.f("fk_label_left_trajectory_id_trajectory")
        ),
        sa.ForeignKeyConstraint(["pair_id"], ["pair.id"], name=op.f("fk_label_pair_id_pair")),
        sa.ForeignKeyConstraint(
            ["preferred_trajectory_id"],
            ["trajectory.id"],
            name=op.f("fk_label_preferred_trajectory_id_trajectory"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_label")),
        sa.UniqueConstraint("labeler_id", "client_token", name=op.f("uq_label_labeler_id_client_token")),
        sa.UniqueConstraint("pair_id", "labeler_id", name=op.f("uq_label_pair_id_labeler_id")),
    )
    with op.batch_alter_table("label", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_label_created_at"), ["created_at"], unique=False)
        batch_op.create_index(batch_op.f("ix_label_labeler_id"), ["labeler_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_label_pair_id"), ["pair_id"], unique=False)

    op.create_table(
        "lease",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("pair_id", sa.Integer(), nullable=False),
        sa.Column("labeler_id", sa.Integer(), nullable=False),
        sa.Column("left_trajectory_id", sa.Integer(), nullable=False),
        sa.Column("expires_at", server.db.base.UTCDateTime(), nullable=False),
        sa.Column("created_at", server.db.base.UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["labeler_id"], ["user_account.id"], name=op.f("fk_lease_labeler_id_user_account")
        ),
        sa.ForeignKeyConstraint(
            ["left_trajectory_id"], ["trajectory.id"], name=op.f("fk_lease_left_trajectory_id_trajectory")
        ),
        sa.ForeignKeyConstraint(
            ["pair_id"], ["pair.id"], name=op.f("fk_lease_pair_id_pair"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_lease")),
        sa.UniqueConstraint("pair_id", name=op.f("uq_lease_pair_id")),
    )
    with op.batch_alter_table("lease", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_lease_labeler_id"), ["labeler_id"], unique=False)


def downgrade() -> None:

    with op.batch_alter_table("lease", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_lease_labeler_id"))

    op.drop_table("lease")
    with op.batch_alter_table("label", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_label_pair_id"))
        batch_op.drop_index(batch_op.f("ix_label_labeler_id"))
        batch_op.drop_index(batch_op.f("ix_label_created_at"))

    op.drop_table("label")
    with op.batch_alter_table("pair", schema=None) as batch_op:
        batch_op.drop_index(
            "ix_pair_queue",
            sqlite_where=sa.text("labels_missing > 0"),
            postgresql_where=sa.text("labels_missing > 0"),
        )
        batch_op.drop_index(batch_op.f("ix_pair_batch_id"))

    op.drop_table("pair")
    with op.batch_alter_table("trajectory", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_trajectory_task"))
        batch_op.drop_index(batch_op.f("ix_trajectory_policy_id"))
        batch_op.drop_index(batch_op.f("ix_trajectory_checkpoint_id"))

    op.drop_table("trajectory")
    with op.batch_alter_table("training_metric", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_training_metric_policy_id"))

    op.drop_table("training_metric")
    with op.batch_alter_table("checkpoint", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_checkpoint_policy_id"))

    op.drop_table("checkpoint")
    with op.batch_alter_table("reward_model", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_reward_model_iteration_id"))

    op.drop_table("reward_model")
    with op.batch_alter_table("policy", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_policy_task"))
        batch_op.drop_index(batch_op.f("ix_policy_iteration_id"))

    op.drop_table("policy")
    with op.batch_alter_table("job", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_job_kind"))
        batch_op.drop_index(batch_op.f("ix_job_iteration_id"))

    op.drop_table("job")
    with op.batch_alter_table("batch", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_batch_iteration_id"))

    op.drop_table("batch")
    op.drop_table("user_account")
    op.drop_table("iteration")
