"""Tables of the data model (docs/design.md). Imported by the server and the workers alike.

Every change here needs an Alembic revision in ``migrations/versions``; tests build their database by
running the migrations, and a test compares the migrated schema with these models.
"""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import (
    Boolean,
    CheckConstraint,
    Enum,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    text,
)
from sqlalchemy.orm import Mapped, mapped_column

from server.db.base import Base, JSONType, UTCDateTime, utcnow


def _enum(cls: type[enum.Enum], name: str) -> Enum:
    # Portable VARCHAR + CHECK instead of a native PostgreSQL enum: adding a member is then a plain
    # constraint change in a migration, on both databases.
    return Enum(
        cls,
        name=name,
        native_enum=False,
        create_constraint=True,
        length=32,
        values_callable=lambda members: [m.value for m in members],
    )


class Role(enum.StrEnum):
    labeler = "labeler"
    admin = "admin"


class Choice(enum.StrEnum):
    left = "left"
    right = "right"
    not_sure = "not_sure"


class BatchPurpose(enum.StrEnum):
    train = "train"
    eval = "eval"
    gold = "gold"


class PolicyKind(enum.StrEnum):
    """What made a policy: trained from scratch, uploaded, or fine-tuned from a parent under one of
    the fine-tuning rewards (``worker.training.finetune``'s variants, one kind each)."""

    original = "original"
    rm_finetuned = "rm_finetuned"
    """Fine-tuned with the paper's objective, ``r_task + alpha * c * r_HF`` (variant ``rm``)."""
    re_baseline = "re_baseline"
    """Fine-tuned with the actuator-effort penalty (variant ``reward_engineering``)."""
    kl_ablation = "kl_ablation"
    """Fine-tuned with the RM-only ablation ``r_HF - beta * KL`` (variant ``kl_ablation``)."""
    external = "external"
    """Trajectories uploaded from a researcher's own simulator or a scripted demo."""
    task_finetuned = "task_finetuned"
    """Fine-tuned with the task reward alone (variant ``task``): training longer, without the RM."""


FINETUNED_KINDS = frozenset(
    {PolicyKind.rm_finetuned, PolicyKind.re_baseline, PolicyKind.kl_ablation, PolicyKind.task_finetuned}
)
"""The kinds of policies fine-tuned from a parent policy: each is compared with its original."""

FINETUNE_VARIANT_KIND = {
    "rm": PolicyKind.rm_finetuned,
    "kl_ablation": PolicyKind.kl_ablation,
    "reward_engineering": PolicyKind.re_baseline,
    "task": PolicyKind.task_finetuned,
}
"""The kind of a policy fine-tuned under each ``FinetuneRewardConfig.variant`` (a test keeps the
names equal to the worker's)."""

RM_VARIANTS = frozenset({"rm", "kl_ablation"})
"""The fine-tuning variants whose reward reads an RM."""


class VideoStatus(enum.StrEnum):
    none = "none"
    pending = "pending"
    rendering = "rendering"
    ready = "ready"
    failed = "failed"


class JobStatus(enum.StrEnum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"


class IterationStatus(enum.StrEnum):
    """``created`` until the orchestrator starts it, ``running`` through its phases, then ``done``,
    ``failed`` (a job ran out of attempts, a bad config) or ``cancelled`` (by an admin)."""

    created = "created"
    running = "running"
    done = "done"
    failed = "failed"
    cancelled = "cancelled"


class RewardModelStatus(enum.StrEnum):
    """``created`` by its iteration's ``training_rm`` phase, ``training`` from the start of
    ``rm.train`` (also after a training that raised: its job row has the reason), ``ready`` once its
    files are saved; only a ready RM is downloaded, scores or fine-tunes. The workers never write
    ``failed``: it marks an RM as not to be used (by hand; the tests do)."""

    created = "created"
    training = "training"
    ready = "ready"
    failed = "failed"


class User(Base):
    """A labeler or an admin. Synthetic teachers are labelers whose ``profile`` holds their parameters."""

    __tablename__ = "user_account"

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[Role] = mapped_column(_enum(Role, "role"), default=Role.labeler)
    active: Mapped[bool] = mapped_column(Boolean, default=True)
    profile: Mapped[dict[str, Any] | None] = mapped_column(JSONType, default=None)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Iteration(Base):
    __tablename__ = "iteration"

    id: Mapped[int] = mapped_column(primary_key=True)
    index: Mapped[int] = mapped_column(Integer)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("iteration.id"), default=None)
    status: Mapped[IterationStatus] = mapped_column(
        _enum(IterationStatus, "iteration_status"), default=IterationStatus.created
    )
    phase: Mapped[str | None] = mapped_column(String(32), default=None)
    config: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    results: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    """What workers computed about the iteration for its report (``evaluation``: RM scores of its
    trajectories, diversity, t-SNE plot paths). Config is what was asked; results is what came out."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)


class Policy(Base):
    __tablename__ = "policy"

    id: Mapped[int] = mapped_column(primary_key=True)
    iteration_id: Mapped[int | None] = mapped_column(ForeignKey("iteration.id"), default=None, index=True)
    task: Mapped[str] = mapped_column(String(64), index=True)
    seed: Mapped[int] = mapped_column(Integer, default=0)
    kind: Mapped[PolicyKind] = mapped_column(_enum(PolicyKind, "policy_kind"), default=PolicyKind.original)
    name: Mapped[str | None] = mapped_column(String(128), default=None)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("policy.id"), default=None)
    config: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Checkpoint(Base):
    __tablename__ = "checkpoint"

    id: Mapped[int] = mapped_column(primary_key=True)
    policy_id: Mapped[int] = mapped_column(ForeignKey("policy.id"), index=True)
    step: Mapped[int] = mapped_column(Integer)
    path: Mapped[str] = mapped_column(String(512))
    success_rate: Mapped[float | None] = mapped_column(Float, default=None)
    kept: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    __table_args__ = (UniqueConstraint("policy_id", "step"),)


class TrainingMetric(Base):
    """One row per PPO (or RM) iteration: what the dashboard's learning curves plot."""

    __tablename__ = "training_metric"

    id: Mapped[int] = mapped_column(primary_key=True)
    policy_id: Mapped[int | None] = mapped_column(ForeignKey("policy.id"), default=None, index=True)
    reward_model_id: Mapped[int | None] = mapped_column(ForeignKey("reward_model.id"), default=None)
    step: Mapped[int] = mapped_column(Integer)
    values: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Trajectory(Base):
    __tablename__ = "trajectory"

    id: Mapped[int] = mapped_column(primary_key=True)
    task: Mapped[str] = mapped_column(String(64), index=True)
    policy_id: Mapped[int | None] = mapped_column(ForeignKey("policy.id"), default=None, index=True)
    checkpoint_id: Mapped[int | None] = mapped_column(ForeignKey("checkpoint.id"), default=None, index=True)
    seed: Mapped[int | None] = mapped_column(Integer, default=None)
    length: Mapped[int] = mapped_column(Integer)
    n_hands: Mapped[int] = mapped_column(Integer)
    success: Mapped[bool | None] = mapped_column(Boolean, default=None)
    episode_return: Mapped[float | None] = mapped_column("return", Float, default=None)
    npz_path: Mapped[str] = mapped_column(String(512))
    video_path: Mapped[str | None] = mapped_column(String(512), default=None)
    poster_path: Mapped[str | None] = mapped_column(String(512), default=None)
    video_status: Mapped[VideoStatus] = mapped_column(
        _enum(VideoStatus, "video_status"), default=VideoStatus.none
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Batch(Base):
    __tablename__ = "batch"

    id: Mapped[int] = mapped_column(primary_key=True)
    iteration_id: Mapped[int | None] = mapped_column(ForeignKey("iteration.id"), default=None, index=True)
    purpose: Mapped[BatchPurpose] = mapped_column(_enum(BatchPurpose, "batch_purpose"))
    size: Mapped[int] = mapped_column(Integer)
    labels_per_pair: Mapped[int] = mapped_column(Integer)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("user_account.id"), default=None)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    pair_selection: Mapped[str] = mapped_column(String(16), default="uniform", server_default="uniform")
    """How the pairs were chosen: ``uniform``, or ``disagreement`` / ``entropy`` by the parent RM."""
    uniform_share: Mapped[float | None] = mapped_column(Float, default=None)
    """With a scored selection: the share of each task's pairs drawn uniformly instead."""


class Pair(Base):
    __tablename__ = "pair"

    id: Mapped[int] = mapped_column(primary_key=True)
    batch_id: Mapped[int] = mapped_column(ForeignKey("batch.id"), index=True)
    task: Mapped[str] = mapped_column(String(64))
    trajectory_a_id: Mapped[int] = mapped_column(ForeignKey("trajectory.id"))
    trajectory_b_id: Mapped[int] = mapped_column(ForeignKey("trajectory.id"))
    labels_wanted: Mapped[int] = mapped_column(Integer)
    # Counted down in the same transaction that inserts a label, so that the queue query ("most
    # labels missing first") walks one index instead of counting label rows per pair.
    labels_missing: Mapped[int] = mapped_column(Integer)
    gold_preferred_id: Mapped[int | None] = mapped_column(ForeignKey("trajectory.id"), default=None)
    """For gold pairs: the trajectory whose answer is known to be better."""
    selection_score: Mapped[float | None] = mapped_column(Float, default=None)
    """With a scored selection: the pair's score under the batch's ``pair_selection``."""
    selected_uniformly: Mapped[bool | None] = mapped_column(Boolean, default=None)
    """With a scored selection: True for a pair of the uniform share, False for a top-scored one."""
    repeat_of_id: Mapped[int | None] = mapped_column(ForeignKey("pair.id"), default=None)
    """A repeat pair (shown later with swapped sides) points at the pair it repeats."""
    repeat_for_id: Mapped[int | None] = mapped_column(ForeignKey("user_account.id"), default=None)
    """A repeat pair is for the labeler who answered the original, and for nobody else."""
    not_before: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    """Not served before this time (repeats come back later, not right after the original)."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    __table_args__ = (
        CheckConstraint("trajectory_a_id <> trajectory_b_id", name="distinct_trajectories"),
        CheckConstraint(
            "labels_missing >= 0 AND labels_missing <= labels_wanted", name="labels_missing_range"
        ),
        Index(
            "ix_pair_queue",
            "labels_missing",
            "id",
            sqlite_where=text("labels_missing > 0"),
            postgresql_where=text("labels_missing > 0"),
        ),
    )


class Lease(Base):
    """A labeler's hold on a pair. One row per pair at most: acquiring is an upsert that only
    succeeds when the existing row has expired, which makes double leasing impossible on both
    SQLite and PostgreSQL without table locks."""

    __tablename__ = "lease"

    id: Mapped[int] = mapped_column(primary_key=True)
    pair_id: Mapped[int] = mapped_column(ForeignKey("pair.id", ondelete="CASCADE"), unique=True)
    labeler_id: Mapped[int] = mapped_column(ForeignKey("user_account.id"), index=True)
    left_trajectory_id: Mapped[int] = mapped_column(ForeignKey("trajectory.id"))
    expires_at: Mapped[datetime] = mapped_column(UTCDateTime)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class LoginThrottle(Base):
    """Failed logins of one key (``user:<name>`` or ``ip:<address>``) in the current window; a key
    that reaches its limit is refused until ``locked_until``."""

    __tablename__ = "login_throttle"

    key: Mapped[str] = mapped_column(String(200), primary_key=True)
    failures: Mapped[int] = mapped_column(default=0)
    window_started_at: Mapped[datetime] = mapped_column(UTCDateTime)
    locked_until: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)


class Label(Base):
    __tablename__ = "label"

    id: Mapped[int] = mapped_column(primary_key=True)
    pair_id: Mapped[int] = mapped_column(ForeignKey("pair.id"), index=True)
    labeler_id: Mapped[int] = mapped_column(ForeignKey("user_account.id"), index=True)
    choice: Mapped[Choice] = mapped_column(_enum(Choice, "choice"))
    left_trajectory_id: Mapped[int] = mapped_column(ForeignKey("trajectory.id"))
    """Which trajectory was shown on the left: the choice is relative to it."""
    preferred_trajectory_id: Mapped[int | None] = mapped_column(ForeignKey("trajectory.id"), default=None)
    """The chosen trajectory (None for not_sure), resolved from choice and the shown side."""
    watch_ms: Mapped[int | None] = mapped_column(Integer, default=None)
    tags: Mapped[list[str]] = mapped_column(JSONType, default=list)
    client_token: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow, index=True)

    __table_args__ = (
        UniqueConstraint("labeler_id", "client_token"),
        UniqueConstraint("pair_id", "labeler_id"),
    )


class RewardModel(Base):
    __tablename__ = "reward_model"

    id: Mapped[int] = mapped_column(primary_key=True)
    iteration_id: Mapped[int | None] = mapped_column(ForeignKey("iteration.id"), default=None, index=True)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("reward_model.id"), default=None)
    status: Mapped[RewardModelStatus] = mapped_column(
        _enum(RewardModelStatus, "reward_model_status"), default=RewardModelStatus.created
    )
    path: Mapped[str | None] = mapped_column(String(512), default=None)
    config: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Job(Base):
    """The truth about a background task: the broker may lose a message, the row does not."""

    __tablename__ = "job"

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(64), index=True)
    """The Celery task name, e.g. ``ppo.train_policy``."""
    target_id: Mapped[int | None] = mapped_column(Integer, default=None)
    iteration_id: Mapped[int | None] = mapped_column(ForeignKey("iteration.id"), default=None, index=True)
    status: Mapped[JobStatus] = mapped_column(_enum(JobStatus, "job_status"), default=JobStatus.queued)
    phase: Mapped[str | None] = mapped_column(String(64), default=None)
    current: Mapped[int] = mapped_column(Integer, default=0)
    total: Mapped[int | None] = mapped_column(Integer, default=None)
    message: Mapped[str | None] = mapped_column(Text, default=None)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    heartbeat_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    queued_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=utcnow)
    """When its message was last sent (created, or sent again). A job still ``queued`` long after
    this lost its message (the sender died between commit and send, or the broker lost it) or waits
    behind busy workers; the reaper sends it again, which is harmless in the second case."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
