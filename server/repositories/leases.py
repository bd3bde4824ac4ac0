"""The pair queue: which pair a labeler gets next, and the lease that holds it.

A lease row is unique per pair. Acquiring is ``INSERT .. ON CONFLICT (pair_id) DO UPDATE .. WHERE
the old lease expired RETURNING id``: of two labelers racing for one pair exactly one gets a row
back, on SQLite and on PostgreSQL, with no table lock.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import and_, exists, or_, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from server.db.models import Label, Lease, Pair


def held_by(session: Session, labeler_id: int, now: datetime, exclude: Sequence[int] = ()) -> Lease | None:
    """The labeler's oldest unexpired lease outside ``exclude`` (the pairs the page already shows)."""
    query = select(Lease).where(Lease.labeler_id == labeler_id, Lease.expires_at > now)
    if exclude:
        query = query.where(Lease.pair_id.not_in(list(exclude)))
    return session.scalars(query.order_by(Lease.id).limit(1)).first()


def for_pair(session: Session, pair_id: int, *, lock: bool = False) -> Lease | None:
    query = select(Lease).where(Lease.pair_id == pair_id)
    if lock:
        query = query.with_for_update()
    return session.scalars(query).one_or_none()


def candidate_pairs(
    session: Session,
    labeler_id: int,
    now: datetime,
    limit: int,
    exclude: Sequence[int] = (),
    *,
    lock: bool = True,
) -> list[tuple[int, int]]:
    """Open pairs this labeler may take: ``(pair_id, labels_missing)``, most labels missing first.

    Never a pair this labeler labelled, never a pair another labeler holds an unexpired lease on,
    never another labeler's repeat pair, never a pair before its ``not_before``. With ``lock``
    (PostgreSQL) rows that a concurrent acquire has locked are skipped, so an empty answer may
    only mean "all busy for a moment"; ``lock=False`` tells the two apart.
    """
    labelled_by_me = exists().where(and_(Label.pair_id == Pair.id, Label.labeler_id == labeler_id))
    held_by_other = exists().where(
        and_(Lease.pair_id == Pair.id, Lease.expires_at > now, Lease.labeler_id != labeler_id)
    )
    query = (
        select(Pair.id, Pair.labels_missing)
        .where(Pair.labels_missing > 0, ~labelled_by_me, ~held_by_other)
        .where(or_(Pair.repeat_for_id.is_(None), Pair.repeat_for_id == labeler_id))
        .where(or_(Pair.not_before.is_(None), Pair.not_before <= now))
        .where(Pair.id.not_in(list(exclude)) if exclude else True)
        # Both keys descending so that one backward scan of ix_pair_queue serves the query.
        .order_by(Pair.labels_missing.desc(), Pair.id.desc())
        .limit(limit)
    )
    if lock:
        # PostgreSQL: concurrent labelers skip each other's candidates instead of queueing on
        # (and deadlocking over) the same lease rows; SQLite has one writer and ignores this.
        query = query.with_for_update(skip_locked=True, of=Pair)
    return [(row[0], row[1]) for row in session.execute(query)]


def try_acquire(
    session: Session,
    pair_id: int,
    labeler_id: int,
    left_trajectory_id: int,
    now: datetime,
    expires_at: datetime,
) -> bool:
    """Take the lease on ``pair_id`` unless someone else holds an unexpired one."""
    insert = postgresql.insert if session.get_bind().dialect.name == "postgresql" else sqlite.insert
    values = {
        "pair_id": pair_id,
        "labeler_id": labeler_id,
        "left_trajectory_id": left_trajectory_id,
        "expires_at": expires_at,
        "created_at": now,
    }
    statement = insert(Lease).values(**values)
    statement = statement.on_conflict_do_update(
        index_elements=[Lease.pair_id],
        set_={
            k: statement.excluded[k] for k in ("labeler_id", "left_trajectory_id", "expires_at", "created_at")
        },
        where=Lease.expires_at <= now,
    ).returning(Lease.id)
    return session.execute(statement).first() is not None


def extend(lease: Lease, expires_at: datetime) -> None:
    lease.expires_at = expires_at


def release(session: Session, lease: Lease) -> None:
    session.delete(lease)
