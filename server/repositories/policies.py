"""SQL of a policy's training: its set (Alg. 1's S), its metric rows and its checkpoint rows; policy
rows by id and the metric rows the dashboard's learning curves read."""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import Checkpoint, Policy, TrainingMetric


def earlier_in_set(session: Session, policy: Policy) -> list[int]:
    """Ids of the policies of ``policy``'s set (same iteration, task and kind) created before it."""
    same_iteration = (
        Policy.iteration_id.is_(None)
        if policy.iteration_id is None
        else Policy.iteration_id == policy.iteration_id
    )
    return list(
        session.scalars(
            select(Policy.id)
            .where(
                Policy.task == policy.task, Policy.kind == policy.kind, Policy.id < policy.id, same_iteration
            )
            .order_by(Policy.id)
        )
    )


def record_metrics(session: Session, policy_id: int, step: int, values: Mapping[str, Any]) -> None:
    """The metrics row of ``(policy_id, step)``, replacing one a resumed run wrote before."""
    session.execute(
        delete(TrainingMetric).where(TrainingMetric.policy_id == policy_id, TrainingMetric.step == step)
    )
    session.add(TrainingMetric(policy_id=policy_id, step=step, values=dict(values), created_at=utcnow()))


def save_checkpoint(
    session: Session, policy_id: int, step: int, path: str, success_rate: float | None, kept: bool | None
) -> Checkpoint:
    """The checkpoint row of ``(policy_id, step)`` at ``path``, created or updated; its evaluation
    (``success_rate``, ``kept``) is written when given and left as it was when None."""
    row = session.scalars(
        select(Checkpoint).where(Checkpoint.policy_id == policy_id, Checkpoint.step == step)
    ).one_or_none()
    if row is None:
        row = Checkpoint(policy_id=policy_id, step=step, path=path, created_at=utcnow())
        session.add(row)
    row.path = path
    if success_rate is not None:
        row.success_rate = success_rate
    if kept is not None:
        row.kept = kept
    return row


def by_ids(session: Session, ids: Collection[int]) -> list[Policy]:
    """The policies with these ids, by id."""
    if not ids:
        return []
    return list(session.scalars(select(Policy).where(Policy.id.in_(ids)).order_by(Policy.id)))


def metrics_version(session: Session, policy_ids: Sequence[int]) -> tuple[int, int | None]:
    """``(count, largest id)`` of the metric rows of these policies: one aggregate, no rows loaded."""
    count, last_id = session.execute(
        select(func.count(TrainingMetric.id), func.max(TrainingMetric.id)).where(
            TrainingMetric.policy_id.in_(policy_ids)
        )
    ).one()
    return count, last_id


def metrics_of(session: Session, policy_ids: Sequence[int]) -> list[TrainingMetric]:
    """The metric rows of these policies, by policy and then step."""
    if not policy_ids:
        return []
    return list(
        session.scalars(
            select(TrainingMetric)
            .where(TrainingMetric.policy_id.in_(policy_ids))
            .order_by(TrainingMetric.policy_id, TrainingMetric.step)
        )
    )
