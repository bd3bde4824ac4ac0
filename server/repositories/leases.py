"""The pair queue: which pair a labeler gets next, and the lease that holds it.

A lease row is unique per pair. Acquiring is ``INSERT .. ON CONFLICT (pair_id) DO UPDATE .. WHERE
the old lease expired RETURNING id``: of two labelers racing for one pair exactly one gets a row
back, on SQLite and on PostgreSQL, with no table lock.

Lock order on PostgreSQL: a transaction that writes a pair's row and its lease row locks the pair
first. Next-pair locks its candidate pairs (``FOR UPDATE SKIP LOCKED``) and then upserts one
lease; a submission counts the label off the pair (``UPDATE pair``) and then deletes its lease.
Renewing a held lease and handing one back lock the lease row alone; batches and repeat pairs
only insert new pair rows, and no other path writes either table. A submission that deleted the
lease first deadlocked with a next-pair that had locked the pair the moment its lease lapsed and
then waited for the lease row.

These are the statements of the labeling hot path (every next-pair and every label runs them), so
they are Core statements built once, at import, with bound parameters: building a statement
costs more Python than SQLAlchemy's cached compilation and the SQL together (profiled: about
half of a round's CPU went to constructing the ORM versions of the same queries).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import (
    Row,
    Select,
    Table,
    and_,
    bindparam,
    delete,
    exists,
    func,
    literal_column,
    or_,
    select,
    update,
)
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session
from sqlalchemy.sql.dml import ReturningInsert
from sqlalchemy.sql.elements import BindParameter, ColumnElement

from server.db.base import table_of
from server.db.models import Label, Lease, Pair, Trajectory

lease_table = table_of(Lease)
pair_table = table_of(Pair)
label_table = table_of(Label)
trajectory_table = table_of(Trajectory)


@dataclass(frozen=True)
class QueuedPair:
    """The columns of a pair that serving it needs."""

    id: int
    task: str
    trajectory_a_id: int
    trajectory_b_id: int
    repeat_of_id: int | None


PAIR_COLUMNS = (
    pair_table.c.id,
    pair_table.c.task,
    pair_table.c.trajectory_a_id,
    pair_table.c.trajectory_b_id,
    pair_table.c.repeat_of_id,
)

_EXCLUDE: BindParameter[list[int]] = bindparam("exclude", expanding=True)

_HELD_BY = (
    select(lease_table.c.pair_id, lease_table.c.left_trajectory_id)
    .where(
        lease_table.c.labeler_id == bindparam("labeler_id"),
        lease_table.c.expires_at > bindparam("now"),
        lease_table.c.pair_id.not_in(_EXCLUDE),
    )
    .order_by(lease_table.c.id)
    .limit(1)
)

_EXTEND = (
    update(lease_table)
    .where(lease_table.c.pair_id == bindparam("p_id"), lease_table.c.labeler_id == bindparam("l_id"))
    .values(expires_at=bindparam("expires_at"))
    .returning(lease_table.c.id)
)

_PAIR_BY_ID = select(*PAIR_COLUMNS).where(pair_table.c.id == bindparam("pair_id"))


def _open_to_me() -> tuple[ColumnElement[bool], ...]:
    """The conditions on a pair row under which the ``labeler_id`` parameter may take it, leases
    aside: it still wants labels, has none of theirs, is not another labeler's repeat, is past its
    ``not_before`` and outside ``exclude``."""
    labelled_by_me = exists().where(
        and_(label_table.c.pair_id == pair_table.c.id, label_table.c.labeler_id == bindparam("labeler_id"))
    )
    return (
        # A literal 0, not a bound parameter: a plan made without the value (PostgreSQL's
        # generic plans of prepared statements) can then still prove that the partial index
        # ix_pair_queue (WHERE labels_missing > 0) covers the query.
        pair_table.c.labels_missing > literal_column("0"),
        ~labelled_by_me,
        or_(pair_table.c.repeat_for_id.is_(None), pair_table.c.repeat_for_id == bindparam("labeler_id")),
        or_(pair_table.c.not_before.is_(None), pair_table.c.not_before <= bindparam("now")),
        pair_table.c.id.not_in(_EXCLUDE),
    )


def _leased_by_another() -> ColumnElement[bool]:
    """A lease row of another labeler than ``labeler_id`` that has not expired by ``now``."""
    return and_(
        lease_table.c.expires_at > bindparam("now"), lease_table.c.labeler_id != bindparam("labeler_id")
    )


def _candidates(lock: bool) -> Select:
    """The queue query: PAIR_COLUMNS and labels_missing of the open pairs a labeler may take."""
    held_by_other = exists().where(and_(lease_table.c.pair_id == pair_table.c.id, _leased_by_another()))
    query = (
        select(*PAIR_COLUMNS, pair_table.c.labels_missing)
        .where(*_open_to_me(), ~held_by_other)
        # Both keys descending so that one backward scan of ix_pair_queue serves the query.
        .order_by(pair_table.c.labels_missing.desc(), pair_table.c.id.desc())
        .limit(bindparam("limit"))
    )
    if lock:
        # PostgreSQL: concurrent labelers skip each other's candidates instead of queueing on
        # (and deadlocking over) the same lease rows; SQLite has one writer and ignores this.
        query = query.with_for_update(skip_locked=True, of=pair_table)
    return query


_CANDIDATES = {True: _candidates(lock=True), False: _candidates(lock=False)}


def _soonest_release() -> Select:
    """The earliest expiry of other labelers' leases on open pairs this labeler may take later."""
    return (
        select(func.min(lease_table.c.expires_at))
        .select_from(pair_table.join(lease_table, lease_table.c.pair_id == pair_table.c.id))
        .where(*_open_to_me(), _leased_by_another())
    )


_SOONEST_RELEASE = _soonest_release()


def _acquire(
    insert: Callable[[Table], postgresql.Insert | sqlite.Insert],
) -> ReturningInsert[Any]:
    """The lease upsert, built with the dialect's ``insert`` (SQLite and PostgreSQL both have
    ``ON CONFLICT .. DO UPDATE .. WHERE``)."""
    statement = insert(lease_table).values(
        pair_id=bindparam("p_id"),
        labeler_id=bindparam("labeler_id"),
        left_trajectory_id=bindparam("left_trajectory_id"),
        expires_at=bindparam("expires_at"),
        created_at=bindparam("now"),
    )
    return statement.on_conflict_do_update(
        index_elements=[lease_table.c.pair_id],
        set_={
            k: statement.excluded[k] for k in ("labeler_id", "left_trajectory_id", "expires_at", "created_at")
        },
        where=lease_table.c.expires_at <= bindparam("now"),
    ).returning(lease_table.c.id)


_ACQUIRE = {"postgresql": _acquire(postgresql.insert), "sqlite": _acquire(sqlite.insert)}

_RELEASE_MINE = (
    delete(lease_table)
    .where(
        lease_table.c.pair_id == bindparam("p_id"),
        lease_table.c.labeler_id == bindparam("labeler_id"),
        lease_table.c.expires_at > bindparam("now"),
    )
    .returning(lease_table.c.left_trajectory_id)
)

_MEDIA = select(trajectory_table.c.id, trajectory_table.c.video_path, trajectory_table.c.poster_path).where(
    trajectory_table.c.id.in_(bindparam("ids", expanding=True))
)


def _queued(row: Row) -> QueuedPair:
    return QueuedPair(row[0], row[1], row[2], row[3], row[4])


def held_by(
    session: Session, labeler_id: int, now: datetime, exclude: Sequence[int] = ()
) -> tuple[int, int] | None:
    """``(pair_id, left_trajectory_id)`` of the labeler's oldest unexpired lease outside
    ``exclude`` (the pairs the page already shows), or None."""
    row = (
        session.connection()
        .execute(_HELD_BY, {"labeler_id": labeler_id, "now": now, "exclude": list(exclude)})
        .first()
    )
    return None if row is None else (row[0], row[1])


def extend(session: Session, pair_id: int, labeler_id: int, expires_at: datetime) -> bool:
    """Renew the labeler's lease on the pair; False when it is no longer theirs: on PostgreSQL a
    concurrent submission or release may delete it, or another labeler take it over once it
    lapsed, between :func:`held_by` and this statement."""
    params = {"p_id": pair_id, "l_id": labeler_id, "expires_at": expires_at}
    return session.connection().execute(_EXTEND, params).first() is not None


def queued_pair(session: Session, pair_id: int) -> QueuedPair | None:
    row = session.connection().execute(_PAIR_BY_ID, {"pair_id": pair_id}).first()
    return None if row is None else _queued(row)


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
) -> list[tuple[QueuedPair, int]]:
    """Open pairs this labeler may take: ``(pair, labels_missing)``, most labels missing first.

    Never a pair this labeler labelled, never a pair another labeler holds an unexpired lease on,
    never another labeler's repeat pair, never a pair before its ``not_before``. With ``lock``
    (PostgreSQL) rows that a concurrent acquire has locked are skipped, so an empty answer may
    only mean "all busy for a moment"; ``lock=False`` tells the two apart.
    """
    rows = session.connection().execute(
        _CANDIDATES[lock], {"labeler_id": labeler_id, "now": now, "limit": limit, "exclude": list(exclude)}
    )
    return [(_queued(row), row[5]) for row in rows]


def soonest_release(
    session: Session, labeler_id: int, now: datetime, exclude: Sequence[int] = ()
) -> datetime | None:
    """When the first of the other labelers' leases on open pairs this labeler may still take
    (not labelled by them, not another's repeat, past ``not_before``, outside ``exclude``) ends,
    or None when no such lease exists. Such a pair comes back to the queue when its holder answers
    (if it needs more than that one label) or lets the lease lapse."""
    params = {"labeler_id": labeler_id, "now": now, "exclude": list(exclude)}
    value: datetime | None = session.connection().execute(_SOONEST_RELEASE, params).scalar()
    return value


def try_acquire(
    session: Session,
    pair_id: int,
    labeler_id: int,
    left_trajectory_id: int,
    now: datetime,
    expires_at: datetime,
) -> bool:
    """Take the lease on ``pair_id`` unless someone else holds an unexpired one."""
    connection = session.connection()
    params = {
        "p_id": pair_id,
        "labeler_id": labeler_id,
        "left_trajectory_id": left_trajectory_id,
        "expires_at": expires_at,
        "now": now,
    }
    return connection.execute(_ACQUIRE[connection.dialect.name], params).first() is not None


def release_mine(session: Session, pair_id: int, labeler_id: int, now: datetime) -> int | None:
    """Delete the labeler's unexpired lease on the pair; its left trajectory, or None when the
    labeler held no such lease (nothing is deleted then)."""
    row = (
        session.connection()
        .execute(_RELEASE_MINE, {"p_id": pair_id, "labeler_id": labeler_id, "now": now})
        .first()
    )
    return None if row is None else row[0]


def media_paths(session: Session, trajectory_ids: Sequence[int]) -> dict[int, tuple[str | None, str | None]]:
    """``{trajectory_id: (video_path, poster_path)}``."""
    rows = session.connection().execute(_MEDIA, {"ids": list(set(trajectory_ids))})
    return {row[0]: (row[1], row[2]) for row in rows}


def holds_trajectory(session: Session, labeler_id: int, trajectory_id: int, now: datetime) -> bool:
    """Whether the labeler holds an unexpired lease on a pair that shows the trajectory."""
    holds = exists().where(
        and_(
            Lease.pair_id == Pair.id,
            Lease.labeler_id == labeler_id,
            Lease.expires_at > now,
            or_(Pair.trajectory_a_id == trajectory_id, Pair.trajectory_b_id == trajectory_id),
        )
    )
    return bool(session.scalar(select(holds)))


def release(session: Session, lease: Lease) -> None:
    session.delete(lease)
