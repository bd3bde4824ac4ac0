from __future__ import annotations

from datetime import datetime

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from server.db.models import Batch, Label, Pair, User


def by_client_token(session: Session, labeler_id: int, client_token: str) -> Label | None:
    return session.scalars(
        select(Label).where(Label.labeler_id == labeler_id, Label.client_token == client_token)
    ).one_or_none()


def by_pair_and_labeler(session: Session, pair_id: int, labeler_id: int) -> Label | None:
    return session.scalars(
        select(Label).where(Label.pair_id == pair_id, Label.labeler_id == labeler_id)
    ).one_or_none()


def add(session: Session, label: Label) -> Label:
    session.add(label)
    session.flush()
    return label


def count_one_more(session: Session, pair_id: int) -> bool:
    """Count one label off the pair; False when the pair already has all it wants."""
    result = session.execute(
        update(Pair)
        .where(Pair.id == pair_id, Pair.labels_missing > 0)
        .values(labels_missing=Pair.labels_missing - 1)
    )
    return result.rowcount == 1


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
