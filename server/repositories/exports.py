"""SQL of the preference export (``server/services/exports.py``): the rows of each table of the zip.

Every table is limited to the pairs of one batch (``batch_id``), or takes every pair when it is
None. The row functions return the result in chunks of ``chunk_rows`` rows (``yield_per``), so the
service writes each chunk as a Parquet row group while the next is read; the query runs when the
first chunk is asked for. Column order is the order the service's table schemas expect.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

from sqlalchemy import ColumnElement, CompoundSelect, Row, Select, func, select
from sqlalchemy.orm import Session

from server.db.models import Batch, Label, Pair, Policy, Trajectory, User

Chunks = Iterator[Sequence[Row[Any]]]
"""Query results in chunks of rows."""


def _pair_filter(batch_id: int | None) -> list[ColumnElement[bool]]:
    """The condition that keeps the pairs of the export (none: every pair)."""
    return [Pair.batch_id == batch_id] if batch_id is not None else []


def _trajectory_ids_in_pairs(batch_id: int | None) -> CompoundSelect:
    """The ids of the trajectories shown in the export's pairs, as a subquery."""
    pair_filter = _pair_filter(batch_id)
    return (
        select(Pair.trajectory_a_id)
        .where(*pair_filter)
        .union(select(Pair.trajectory_b_id).where(*pair_filter))
    )


def _policy_ids_in_pairs(batch_id: int | None) -> Select[Any]:
    """The policy ids of the trajectories shown in the export's pairs, as a subquery."""
    return select(Trajectory.policy_id).where(Trajectory.id.in_(_trajectory_ids_in_pairs(batch_id)))


def _chunks(session: Session, query: Select[*tuple[Any, ...]], chunk_rows: int) -> Chunks:
    """The query's rows, ``chunk_rows`` at a time; it runs on the first ``next``."""
    result = session.execute(query.execution_options(yield_per=chunk_rows))
    yield from result.partitions()


def label_rows(session: Session, batch_id: int | None, chunk_rows: int) -> Chunks:
    """Per label on the export's pairs, in label order: ``(label_id, pair_id, batch_id, task,
    labeler_id, username, choice, left_trajectory_id, trajectory_a_id, trajectory_b_id,
    preferred_trajectory_id, watch_ms, tags, created_at)``."""
    query = (
        select(
            Label.id,
            Label.pair_id,
            Pair.batch_id,
            Pair.task,
            Label.labeler_id,
            User.username,
            Label.choice,
            Label.left_trajectory_id,
            Pair.trajectory_a_id,
            Pair.trajectory_b_id,
            Label.preferred_trajectory_id,
            Label.watch_ms,
            Label.tags,
            Label.created_at,
        )
        .join(Pair, Pair.id == Label.pair_id)
        .join(User, User.id == Label.labeler_id)
        .where(*_pair_filter(batch_id))
        .order_by(Label.id)
    )
    return _chunks(session, query, chunk_rows)


def labeler_rows(session: Session, batch_id: int | None, chunk_rows: int) -> Chunks:
    """Per account with labels on the export's pairs, in id order: ``(user_id, username, role,
    active, labels on those pairs, profile, created_at)``."""
    per_labeler = (
        select(Label.labeler_id, func.count(Label.id).label("labels"))
        .join(Pair, Pair.id == Label.pair_id)
        .where(*_pair_filter(batch_id))
        .group_by(Label.labeler_id)
        .subquery()
    )
    query = (
        select(
            User.id,
            User.username,
            User.role,
            User.active,
            per_labeler.c.labels,
            User.profile,
            User.created_at,
        )
        .join(per_labeler, per_labeler.c.labeler_id == User.id)
        .order_by(User.id)
    )
    return _chunks(session, query, chunk_rows)


def pair_rows(session: Session, batch_id: int | None, chunk_rows: int) -> Chunks:
    """Per export pair, in id order: ``(pair_id, batch_id, batch purpose, task, trajectory_a_id,
    trajectory_b_id, labels_wanted, labels received, gold_preferred_id, repeat_of_id, the batch's
    pair_selection, selection_score, selected_uniformly)``."""
    query = (
        select(
            Pair.id,
            Pair.batch_id,
            Batch.purpose,
            Pair.task,
            Pair.trajectory_a_id,
            Pair.trajectory_b_id,
            Pair.labels_wanted,
            Pair.labels_wanted - Pair.labels_missing,
            Pair.gold_preferred_id,
            Pair.repeat_of_id,
            Batch.pair_selection,
            Pair.selection_score,
            Pair.selected_uniformly,
        )
        .join(Batch, Batch.id == Pair.batch_id)
        .where(*_pair_filter(batch_id))
        .order_by(Pair.id)
    )
    return _chunks(session, query, chunk_rows)


def trajectory_rows(session: Session, batch_id: int | None, chunk_rows: int) -> Chunks:
    """Per trajectory shown in the export's pairs, in id order: ``(trajectory_id, task, policy_id,
    checkpoint_id, seed, length, n_hands, success, episode_return, npz_path)``."""
    query = (
        select(
            Trajectory.id,
            Trajectory.task,
            Trajectory.policy_id,
            Trajectory.checkpoint_id,
            Trajectory.seed,
            Trajectory.length,
            Trajectory.n_hands,
            Trajectory.success,
            Trajectory.episode_return,
            Trajectory.npz_path,
        )
        .where(Trajectory.id.in_(_trajectory_ids_in_pairs(batch_id)))
        .order_by(Trajectory.id)
    )
    return _chunks(session, query, chunk_rows)


def policy_rows(session: Session, batch_id: int | None, chunk_rows: int) -> Chunks:
    """Per policy of a trajectory shown in the export's pairs, in id order: ``(policy_id,
    iteration_id, task, seed, kind, name, parent_id)``."""
    query = (
        select(
            Policy.id,
            Policy.iteration_id,
            Policy.task,
            Policy.seed,
            Policy.kind,
            Policy.name,
            Policy.parent_id,
        )
        .where(Policy.id.in_(_policy_ids_in_pairs(batch_id)))
        .order_by(Policy.id)
    )
    return _chunks(session, query, chunk_rows)


def policies(session: Session, batch_id: int | None) -> list[Policy]:
    """The policies of the trajectories shown in the export's pairs, in id order."""
    return list(
        session.scalars(
            select(Policy).where(Policy.id.in_(_policy_ids_in_pairs(batch_id))).order_by(Policy.id)
        )
    )
