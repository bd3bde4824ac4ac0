"""The labeling rules (docs/iterations.md): who gets which pair next, and what a submitted label does."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import Row
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import Choice, Label, Pair
from server.db.session import begin_write
from server.repositories import labels as labels_repo
from server.repositories import leases as leases_repo
from server.repositories.leases import QueuedPair
from server.schemas.labels import LabelCreate
from server.services.errors import Conflict, NotFound, ServiceError

CANDIDATES_PER_TRY = 16
ACQUIRE_ROUNDS = 4
BUSY_RETRY_SECONDS = 0.01
RETRY_AFTER_CAP_SECONDS = 30
"""The longest ``Retry-After`` of an empty queue: the labeling page's own poll period."""


@dataclass(frozen=True)
class LeasedPair:
    pair: QueuedPair
    left_trajectory_id: int
    right_trajectory_id: int
    expires_at: datetime
    media: dict[int, tuple[str | None, str | None]]
    """``{trajectory_id: (video_path, poster_path)}`` of both sides, read in the same transaction."""


def next_pair(
    session: Session,
    labeler_id: int,
    lease_seconds: int,
    exclude: Sequence[int] = (),
    rng: random.Random | None = None,
) -> LeasedPair | None:
    """Lease the next pair for a labeler, or None when nothing is left for them.

    A labeler who already holds a pair gets the same pair again (a reload must not skip it), with
    the lease renewed, unless that pair is in ``exclude``: the labeling page prefetches the next
    pair while the current one, which it names in ``exclude``, is still on screen. Otherwise the
    pairs with the most labels missing come first; among equals the order is shuffled so that
    concurrent labelers rarely race for the same row. Everything is read before the commit, so
    the caller needs no second transaction (and no pooled connection) to answer.
    """
    rng = rng or random.SystemRandom()
    begin_write(session)
    now = utcnow()
    expires_at = now + timedelta(seconds=lease_seconds)

    held = leases_repo.held_by(session, labeler_id, now, exclude)
    if held is not None:
        pair_id, left = held
        # A lease gone by the time it is renewed (the labeler's own answer or release committed
        # in between, or another labeler took it over once it lapsed) must not be served as
        # held: the queue below decides instead.
        if leases_repo.extend(session, pair_id, labeler_id, expires_at):
            pair = leases_repo.queued_pair(session, pair_id)
            assert pair is not None
            return _commit_leased(session, pair, left, expires_at)

    for _ in range(ACQUIRE_ROUNDS):
        candidates = leases_repo.candidate_pairs(session, labeler_id, now, CANDIDATES_PER_TRY, exclude)
        if not candidates:
            if leases_repo.candidate_pairs(session, labeler_id, now, 1, exclude, lock=False):
                # Open pairs exist, all locked by concurrent acquires (their transactions last
                # milliseconds): look again rather than tell this labeler nothing is left.
                time.sleep(BUSY_RETRY_SECONDS)
                continue
            session.commit()
            return None
        rng.shuffle(candidates)
        candidates.sort(key=lambda c: -c[1])  # stable: shuffled within the same number missing
        for pair, _missing in candidates:
            left = _left_for(session, pair, labeler_id, rng)
            if leases_repo.try_acquire(session, pair.id, labeler_id, left, now, expires_at):
                return _commit_leased(session, pair, left, expires_at)
    session.commit()
    return None


def retry_after_seconds(
    session: Session, labeler_id: int, exclude: Sequence[int] = (), *, cap: int = RETRY_AFTER_CAP_SECONDS
) -> int | None:
    """After `next_pair` found nothing: seconds until a pair this labeler may still take can come
    back (the first lease other labelers hold on one ends; at most ``cap``, at least 1), or None
    when none is held, so that nothing more will come until new pairs are queued."""
    now = utcnow()
    ends = leases_repo.soonest_release(session, labeler_id, now, exclude)
    session.commit()
    if ends is None:
        return None
    return max(1, min(cap, math.ceil((ends - now).total_seconds())))


def _commit_leased(session: Session, pair: QueuedPair, left: int, expires_at: datetime) -> LeasedPair:
    right = pair.trajectory_b_id if left == pair.trajectory_a_id else pair.trajectory_a_id
    media = leases_repo.media_paths(session, (left, right))
    session.commit()
    return LeasedPair(pair, left, right, expires_at, media)


def _left_for(session: Session, pair: QueuedPair, labeler_id: int, rng: random.Random) -> int:
    """Random side per lease; a repeat pair shows the trajectories the other way round from the
    labeler's answer to the original, so that a consistent labeler has to press the other key."""
    if pair.repeat_of_id is not None:
        original = labels_repo.by_pair_and_labeler(session, pair.repeat_of_id, labeler_id)
        if original is not None:
            return (
                pair.trajectory_b_id
                if original.left_trajectory_id == pair.trajectory_a_id
                else pair.trajectory_a_id
            )
    return pair.trajectory_a_id if rng.random() < 0.5 else pair.trajectory_b_id


def release_pair(session: Session, labeler_id: int, pair_id: int) -> bool:
    """Give a held pair back to the queue at once (the labeler skipped it or left the page)."""
    begin_write(session)
    lease = leases_repo.for_pair(session, pair_id, lock=True)
    if lease is None or lease.labeler_id != labeler_id:
        session.commit()
        return False
    leases_repo.release(session, lease)
    session.commit()
    return True


def submit_label(
    session: Session,
    labeler_id: int,
    body: LabelCreate,
    *,
    repeat_fraction: float = 0.0,
    repeat_delay_seconds: int = 300,
    rng: random.Random | None = None,
) -> tuple[Label, bool]:
    """Store a label; returns ``(label, created)``. Idempotent on ``(labeler, client_token)``.

    Raises Conflict when the labeler has no lease on the pair, someone else holds it, or the lease
    expired; the label is in the database once this returns with ``created``. With probability
    ``repeat_fraction`` the pair is queued again for this labeler alone, after a delay, to measure
    self-consistency.

    The common case, a labeler answering the pair they hold, is three statements: count the
    label off the pair, delete the lease (which proves it was theirs and unexpired), insert the
    label. Anything else (a repeated ``client_token``, no lease, a full pair) rolls that back and
    is explained by :func:`_refusal`.

    The pair row is written before the lease row because next-pair locks them in that order
    (its candidates ``FOR UPDATE SKIP LOCKED``, then the lease upsert): taking the lease first
    deadlocked with a next-pair that picked the pair up the moment its lease lapsed, each
    waiting for the row the other held (see :mod:`server.repositories.leases`).
    """
    rng = rng or random.SystemRandom()
    begin_write(session)
    now = utcnow()
    try:
        stored = _store_if_leased(session, labeler_id, body, now)
        if stored is not None and rng.random() < repeat_fraction:
            _queue_repeat(session, stored, repeat_delay_seconds)
    except IntegrityError:
        # The same client_token again (or, on PostgreSQL, a concurrent copy of this click).
        stored = None
    if stored is not None:
        session.commit()
        return stored.label, True

    session.rollback()
    begin_write(session)
    existing = labels_repo.by_client_token(session, labeler_id, body.client_token)
    if existing is not None:
        session.commit()
        return _same_submission(existing, body), False
    try:
        raise _refusal(session, labeler_id, body.pair_id, now)
    finally:
        session.rollback()


@dataclass(frozen=True)
class _Stored:
    label: Label
    pair: Row
    """The pair's columns as :func:`labels_repo.count_one_more` returns them, by name."""


def _store_if_leased(session: Session, labeler_id: int, body: LabelCreate, now: datetime) -> _Stored | None:
    """The label stored (not committed), or None when the pair is full or the labeler holds no
    unexpired lease on it; then the caller rolls back whatever this did."""
    # Pair first, then lease: the lock order of every transaction that writes both.
    pair = labels_repo.count_one_more(session, body.pair_id)
    if pair is None:
        return None
    left = leases_repo.release_mine(session, body.pair_id, labeler_id, now)
    if left is None:
        return None
    right = pair.trajectory_b_id if left == pair.trajectory_a_id else pair.trajectory_a_id
    preferred = {Choice.not_sure: None, Choice.left: left, Choice.right: right}[body.choice]
    values = {
        "pair_id": body.pair_id,
        "labeler_id": labeler_id,
        "choice": body.choice,
        "left_trajectory_id": left,
        "preferred_trajectory_id": preferred,
        "watch_ms": body.watch_ms,
        "tags": list(body.tags),
        "client_token": body.client_token,
        "created_at": now,
    }
    label_id = labels_repo.insert_row(session, values)
    return _Stored(Label(id=label_id, **values), pair)


def _refusal(session: Session, labeler_id: int, pair_id: int, now: datetime) -> ServiceError:
    """The error that says why the labeler could not label ``pair_id``."""
    pair = session.get(Pair, pair_id)
    if pair is None:
        return NotFound(f"pair {pair_id} does not exist")
    if labels_repo.by_pair_and_labeler(session, pair_id, labeler_id) is not None:
        return Conflict(f"you already labelled pair {pair_id}")
    lease = leases_repo.for_pair(session, pair_id)
    if lease is None:
        return Conflict(f"you hold no lease on pair {pair_id}; get a pair from GET /api/v1/pairs/next")
    if lease.labeler_id != labeler_id:
        return Conflict(f"pair {pair_id} is leased to another labeler")
    if lease.expires_at <= now:
        return Conflict(
            f"your lease on pair {pair_id} expired at {lease.expires_at.isoformat()}; "
            "get a new pair from GET /api/v1/pairs/next"
        )
    return Conflict(f"pair {pair_id} already has all {pair.labels_wanted} labels it wants")


def _same_submission(existing: Label, body: LabelCreate) -> Label:
    if existing.pair_id != body.pair_id:
        raise Conflict(
            f"client_token {body.client_token!r} was already used for pair {existing.pair_id}; "
            "use a new token for each answer"
        )
    return existing


def _queue_repeat(session: Session, stored: _Stored, delay_seconds: int) -> None:
    original = stored.pair
    if original.repeat_of_id is not None:
        return  # never a repeat of a repeat
    session.add(
        Pair(
            batch_id=original.batch_id,
            task=original.task,
            trajectory_a_id=original.trajectory_a_id,
            trajectory_b_id=original.trajectory_b_id,
            labels_wanted=1,
            labels_missing=1,
            gold_preferred_id=original.gold_preferred_id,
            repeat_of_id=stored.label.pair_id,
            repeat_for_id=stored.label.labeler_id,
            not_before=utcnow() + timedelta(seconds=delay_seconds),
        )
    )
