from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import Row, bindparam, func, insert, select, update
from sqlalchemy.orm import Session

from server.db.base import table_of
from server.db.models import Batch, BatchPurpose, Label, Pair, User

_pair = table_of(Pair)
_label = table_of(Label)

# The hot path of a submission, built once (see server/repositories/leases.py for why).
_COUNT_ONE_MORE = (
    update(_pair)
    .where(_pair.c.id == bindparam("p_id"), _pair.c.labels_missing > 0)
    .values(labels_missing=_pair.c.labels_missing - 1)
    .returning(
        _pair.c.batch_id,
        _pair.c.task,
        _pair.c.trajectory_a_id,
        _pair.c.trajectory_b_id,
        _pair.c.gold_preferred_id,
        _pair.c.repeat_of_id,
    )
)
_INSERT = insert(_label).returning(_label.c.id)


def by_client_token(session: Session, labeler_id: int, client_token: str) -> Label | None:
    return session.scalars(
        select(Label).where(Label.labeler_id == labeler_id, Label.client_token == client_token)
    ).one_or_none()


def by_pair_and_labeler(session: Session, pair_id: int, labeler_id: int) -> Label | None:
    return session.scalars(
        select(Label).where(Label.pair_id == pair_id, Label.labeler_id == labeler_id)
    ).one_or_none()


def insert_row(session: Session, values: dict) -> int:
    """Insert one label row (Core, no ORM flush); its id."""
    return session.connection().execute(_INSERT, values).scalar_one()


def count_one_more(session: Session, pair_id: int) -> Row | None:
    """Count one label off the pair; the pair's ``(batch_id, task, trajectory_a_id,
    trajectory_b_id, gold_preferred_id, repeat_of_id)``, or None when it already has all it wants
    (or does not exist)."""
    return session.connection().execute(_COUNT_ONE_MORE, {"p_id": pair_id}).first()


def counts_for(session: Session, labeler_id: int, since: datetime) -> tuple[int, int]:
    """``(labels since `since`, labels in total)`` of one labeler."""
    row = session.execute(
        select(func.count(Label.id).filter(Label.created_at >= since), func.count(Label.id)).where(
            Label.labeler_id == labeler_id
        )
    ).one()
    return int(row[0]), int(row[1])


def quality_rows(session: Session, iteration_id: int | None = None) -> list[tuple]:
    """Per label: ``(labeler_id, username, pair_id, repeat_of_id, gold_preferred_id, trajectory_a_id,
    choice, preferred_trajectory_id, watch_ms)``, for the label-quality report; all labels, or
    those on pairs of the batches of ``iteration_id``."""
    query = (
        select(
            Label.labeler_id,
            User.username,
            Label.pair_id,
            Pair.repeat_of_id,
            Pair.gold_preferred_id,
            Pair.trajectory_a_id,
            Label.choice,
            Label.preferred_trajectory_id,
            Label.watch_ms,
        )
        .join(Pair, Pair.id == Label.pair_id)
        .join(User, User.id == Label.labeler_id)
        .order_by(Label.id)
    )
    if iteration_id is not None:
        query = query.join(Batch, Batch.id == Pair.batch_id).where(Batch.iteration_id == iteration_id)
    return [tuple(row) for row in session.execute(query)]


def labeler_count(session: Session) -> int:
    """How many distinct labelers have labelled anything (all labels, every batch)."""
    return int(session.scalar(select(func.count(func.distinct(Label.labeler_id)))) or 0)


def iteration_label_times(session: Session, iteration_id: int) -> list[tuple[int, str, datetime]]:
    """``(labeler_id, username, created_at)`` per label on the iteration's batches (train and
    eval), oldest first (ties by label id)."""
    query = (
        select(Label.labeler_id, User.username, Label.created_at)
        .join(Pair, Pair.id == Label.pair_id)
        .join(Batch, Batch.id == Pair.batch_id)
        .join(User, User.id == Label.labeler_id)
        .where(Batch.iteration_id == iteration_id)
        .order_by(Label.created_at, Label.id)
    )
    return [(row[0], row[1], row[2]) for row in session.execute(query)]


def training_rows(
    session: Session, purposes: Sequence[BatchPurpose]
) -> list[tuple[int, int | None, int, int, int | None, int]]:
    """Per label on pairs of batches of ``purposes``, in label order: ``(pair_id, repeat_of_id,
    trajectory_a_id, trajectory_b_id, preferred_trajectory_id, labeler_id)``, what the RM trains on."""
    query = (
        select(
            Label.pair_id,
            Pair.repeat_of_id,
            Pair.trajectory_a_id,
            Pair.trajectory_b_id,
            Label.preferred_trajectory_id,
            Label.labeler_id,
        )
        .join(Pair, Pair.id == Label.pair_id)
        .join(Batch, Batch.id == Pair.batch_id)
        .where(Batch.purpose.in_(purposes))
        .order_by(Label.id)
    )
    return [(row[0], row[1], row[2], row[3], row[4], row[5]) for row in session.execute(query)]
