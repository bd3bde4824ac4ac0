"""SQL of iterations: the rows an iteration owns, read by the API and by the orchestrator alike."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

from sqlalchemy import ColumnElement, Select, func, or_, select
from sqlalchemy.orm import Session, aliased

from server.db.models import (
    Batch,
    BatchPurpose,
    Checkpoint,
    Iteration,
    IterationStatus,
    Job,
    Label,
    Pair,
    Policy,
    PolicyKind,
    RewardModel,
    RewardModelStatus,
    Trajectory,
)


def by_id(session: Session, iteration_id: int, *, for_update: bool = False) -> Iteration | None:
    query = select(Iteration).where(Iteration.id == iteration_id)
    if for_update:
        query = query.with_for_update()
    return session.scalars(query).one_or_none()


def all_in_order(session: Session) -> list[Iteration]:
    """Every iteration, oldest (lowest id) first."""
    return list(session.scalars(select(Iteration).order_by(Iteration.id)))


def listed(session: Session, limit: int = 100) -> list[Iteration]:
    return list(session.scalars(select(Iteration).order_by(Iteration.id.desc()).limit(limit)))


def running_ids(session: Session) -> list[int]:
    unfinished = (IterationStatus.created, IterationStatus.running)
    return list(session.scalars(select(Iteration.id).where(Iteration.status.in_(unfinished))))


def latest_done(session: Session) -> Iteration | None:
    """The latest done iteration that trained a reward model: a baseline arm (``train_rm`` false)
    is continued only when named as a parent."""
    done = session.scalars(
        select(Iteration).where(Iteration.status == IterationStatus.done).order_by(Iteration.id.desc())
    )
    return next((it for it in done if it.config.get("train_rm", True)), None)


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


def label_counts(session: Session, batch_id: int) -> tuple[int, int]:
    """``(labels in, labels wanted)`` over the batch's pairs; repeat pairs (self-consistency
    checks) are not part of what the batch wants."""
    return _label_counts(session, Pair.batch_id == batch_id)


def train_label_counts(session: Session, iteration_id: int) -> tuple[int, int] | None:
    """``(labels in, labels wanted)`` over every train batch of the iteration (a warm-up batch and
    the batch chosen after it count together); None while it has no train batch."""
    train = select(Batch.id).where(Batch.iteration_id == iteration_id, Batch.purpose == BatchPurpose.train)
    if session.scalars(train.limit(1)).first() is None:
        return None
    return _label_counts(session, Pair.batch_id.in_(train))


def _label_counts(session: Session, which: ColumnElement[bool]) -> tuple[int, int]:
    wanted, missing = session.execute(
        select(
            func.coalesce(func.sum(Pair.labels_wanted), 0), func.coalesce(func.sum(Pair.labels_missing), 0)
        ).where(which, Pair.repeat_of_id.is_(None))
    ).one()
    return int(wanted) - int(missing), int(wanted)


def reward_model_of(session: Session, iteration_id: int) -> RewardModel | None:
    return session.scalars(
        select(RewardModel).where(RewardModel.iteration_id == iteration_id).order_by(RewardModel.id).limit(1)
    ).first()


def batches_of(session: Session, iteration_id: int, purpose: BatchPurpose) -> list[Batch]:
    return list(
        session.scalars(
            select(Batch)
            .where(Batch.iteration_id == iteration_id, Batch.purpose == purpose)
            .order_by(Batch.id)
        )
    )


def train_eval_batches_of(
    session: Session, iteration_ids: Sequence[int]
) -> list[tuple[int, BatchPurpose, int]]:
    """``(iteration_id, purpose, batch_id)`` of the train and eval batches of these iterations, by
    batch id."""
    rows = session.execute(
        select(Batch.iteration_id, Batch.purpose, Batch.id)
        .where(
            Batch.iteration_id.in_(iteration_ids), Batch.purpose.in_((BatchPurpose.train, BatchPurpose.eval))
        )
        .order_by(Batch.id)
    ).all()
    return [(cast(int, row[0]), row[1], row[2]) for row in rows]  # iteration_id: filtered on


def eval_batch_of(session: Session, iteration_id: int) -> Batch | None:
    """The iteration's eval batch (``POST /api/v1/iterations/{id}/evaluate`` makes one at most)."""
    batches = batches_of(session, iteration_id, BatchPurpose.eval)
    return batches[0] if batches else None


def root_original(session: Session, policy: Policy) -> Policy:
    """The ``original`` policy at the root of ``policy``'s parent chain (itself when original or
    when the chain ends without one)."""
    seen: set[int] = set()
    current = policy
    while current.kind != PolicyKind.original and current.parent_id is not None and current.id not in seen:
        seen.add(current.id)
        parent = session.get(Policy, current.parent_id)
        if parent is None:
            break
        current = parent
    return current


def selected_checkpoint_id(session: Session, policy: Policy) -> int | None:
    """The checkpoint its iteration collected from (``config.selected_checkpoints``); without a
    record, the orchestrator's rule: its last kept checkpoint, else its last one."""
    iteration = session.get(Iteration, policy.iteration_id) if policy.iteration_id is not None else None
    if iteration is not None:
        chosen = (iteration.config.get("selected_checkpoints") or {}).get(str(policy.id))
        if chosen is not None:
            return int(chosen["checkpoint_id"])
    own = checkpoints_of(session, [policy.id])
    kept = [c for c in own if c.kept]
    return (kept or own)[-1].id if own else None


def reward_model_by_id(session: Session, reward_model_id: int) -> RewardModel | None:
    return session.get(RewardModel, reward_model_id)


def finetuning_reward_model(session: Session, iteration: Iteration) -> RewardModel | None:
    """The RM that fine-tunes an iteration's policies: its config's ``reward_model_id``, else its
    parent iteration's RM (None for an iteration without either); any status."""
    named = iteration.config.get("reward_model_id")
    if named is not None:
        return reward_model_by_id(session, int(named))
    return reward_model_of(session, iteration.parent_id) if iteration.parent_id is not None else None


def ready_reward_model(session: Session, iteration: Iteration) -> RewardModel | None:
    """The RM that judges an iteration's trajectories: its own when ready, else the ready RM that
    fine-tuned its policies (:func:`finetuning_reward_model`)."""
    own = reward_model_of(session, iteration.id)
    if own is not None and own.status == RewardModelStatus.ready:
        return own
    finetuning = finetuning_reward_model(session, iteration)
    if finetuning is not None and finetuning.status == RewardModelStatus.ready:
        return finetuning
    return None


def chain_ids(session: Session, iteration_id: int) -> list[int]:
    """The iteration and its ancestors (``parent_id``), newest first."""
    out: list[int] = []
    current = by_id(session, iteration_id)
    while current is not None and current.id not in out:
        out.append(current.id)
        current = by_id(session, current.parent_id) if current.parent_id is not None else None
    return out


def labelled_train_tasks(session: Session, iteration_ids: list[int]) -> set[str]:
    """Tasks of train-batch pairs of these iterations that have at least one label."""
    if not iteration_ids:
        return set()
    return set(
        session.scalars(
            select(Pair.task)
            .join(Batch, Batch.id == Pair.batch_id)
            .join(Label, Label.pair_id == Pair.id)
            .where(Batch.iteration_id.in_(iteration_ids), Batch.purpose == BatchPurpose.train)
            .distinct()
        )
    )


def _decisive_pair_labels(*conditions: Any) -> tuple[Select[*tuple[Any, ...]], Any, Any]:
    """Labels joined to their pair and both trajectories, repeat and gold pairs left out, in label
    order; also the two trajectory aliases (``a``, ``b``) for the caller's columns and filters."""
    ta, tb = aliased(Trajectory), aliased(Trajectory)
    query = (
        select(
            Pair.task,
            ta.policy_id,
            tb.policy_id,
            Pair.trajectory_a_id,
            Pair.trajectory_b_id,
            Label.preferred_trajectory_id,
        )
        .join(Label, Label.pair_id == Pair.id)
        .join(ta, ta.id == Pair.trajectory_a_id)
        .join(tb, tb.id == Pair.trajectory_b_id)
        .where(Pair.repeat_of_id.is_(None), Pair.gold_preferred_id.is_(None), *conditions)
        .order_by(Label.id)
    )
    return query, ta, tb


def eval_label_rows(
    session: Session, batch_ids: list[int]
) -> list[tuple[str, int | None, int | None, int, int, int | None]]:
    """``(task, policy_a, policy_b, trajectory_a_id, trajectory_b_id, preferred_trajectory_id)`` per
    label on these batches' pairs; repeat and gold pairs left out."""
    if not batch_ids:
        return []
    query, _, _ = _decisive_pair_labels(Pair.batch_id.in_(batch_ids))
    return [tuple(row) for row in session.execute(query)]


def comparison_rows(
    session: Session, policy_ids: list[int]
) -> list[tuple[int | None, int | None, int, int, int | None]]:
    """``(policy_a, policy_b, trajectory_a_id, trajectory_b_id, preferred_trajectory_id)`` per label
    of train and eval batches on pairs with a trajectory of one of ``policy_ids``; repeat and gold
    pairs left out."""
    if not policy_ids:
        return []
    query, ta, tb = _decisive_pair_labels()
    query = query.join(Batch, Batch.id == Pair.batch_id).where(
        Batch.purpose.in_((BatchPurpose.train, BatchPurpose.eval)),
        or_(ta.policy_id.in_(policy_ids), tb.policy_id.in_(policy_ids)),
    )
    return [tuple(row[1:]) for row in session.execute(query)]


def pair_trajectory_ids(session: Session, batch_ids: list[int]) -> list[int]:
    """Every trajectory shown in these batches' pairs."""
    if not batch_ids:
        return []
    rows = session.execute(
        select(Pair.trajectory_a_id, Pair.trajectory_b_id).where(Pair.batch_id.in_(batch_ids))
    )
    return sorted({t for row in rows for t in row})


def trajectories_by_ids(session: Session, ids: list[int]) -> list[Trajectory]:
    if not ids:
        return []
    return list(session.scalars(select(Trajectory).where(Trajectory.id.in_(ids)).order_by(Trajectory.id)))
