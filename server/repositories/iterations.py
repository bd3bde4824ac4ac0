"""SQL of iterations: the rows an iteration owns, read by the API and by the orchestrator alike."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.db.models import (
    Batch,
    BatchPurpose,
    Checkpoint,
    Iteration,
    Job,
    Pair,
    Policy,
    RewardModel,
    Trajectory,
)


def by_id(session: Session, iteration_id: int, *, for_update: bool = False) -> Iteration | None:
    query = select(Iteration).where(Iteration.id == iteration_id)
    if for_update:
        query = query.with_for_update()
    return session.scalars(query).one_or_none()


def listed(session: Session, limit: int = 100) -> list[Iteration]:
    return list(session.scalars(select(Iteration).order_by(Iteration.id.desc()).limit(limit)))


def running_ids(session: Session) -> list[int]:
    return list(session.scalars(select(Iteration.id).where(Iteration.status.in_(("created", "running")))))


def latest_done(session: Session) -> Iteration | None:
    return session.scalars(
        select(Iteration).where(Iteration.status == "done").order_by(Iteration.id.desc()).limit(1)
    ).first()


def next_index(session: Session) -> int:
    return int(session.scalar(select(func.coalesce(func.max(Iteration.index), 0))) or 0) + 1


def jobs_of(session: Session, iteration_id: int) -> list[Job]:
    return list(session.scalars(select(Job).where(Job.iteration_id == iteration_id).order_by(Job.id)))


def policies_of(session: Session, iteration_id: int) -> list[Policy]:
    return list(
        session.scalars(select(Policy).where(Policy.iteration_id == iteration_id).order_by(Policy.id))
    )


def checkpoints_of(session: Session, policy_ids: list[int]) -> list[Checkpoint]:
    return list(
        session.scalars(
            select(Checkpoint).where(Checkpoint.policy_id.in_(policy_ids)).order_by(Checkpoint.step)
        )
    )


def trajectories_of_checkpoints(session: Session, checkpoint_ids: list[int]) -> list[Trajectory]:
    return list(
        session.scalars(
            select(Trajectory).where(Trajectory.checkpoint_id.in_(checkpoint_ids)).order_by(Trajectory.id)
        )
    )


def train_batch_of(session: Session, iteration_id: int) -> Batch | None:
    return session.scalars(
        select(Batch)
        .where(Batch.iteration_id == iteration_id, Batch.purpose == BatchPurpose.train)
        .order_by(Batch.id)
        .limit(1)
    ).first()


def label_counts(session: Session, batch_id: int) -> tuple[int, int]:
    """``(labels in, labels wanted)`` over the batch's pairs; repeat pairs (self-consistency
    checks) are not part of what the batch wants."""
    wanted, missing = session.execute(
        select(
            func.coalesce(func.sum(Pair.labels_wanted), 0), func.coalesce(func.sum(Pair.labels_missing), 0)
        ).where(Pair.batch_id == batch_id, Pair.repeat_of_id.is_(None))
    ).one()
    return int(wanted) - int(missing), int(wanted)


def reward_model_of(session: Session, iteration_id: int) -> RewardModel | None:
    return session.scalars(
        select(RewardModel).where(RewardModel.iteration_id == iteration_id).order_by(RewardModel.id).limit(1)
    ).first()
