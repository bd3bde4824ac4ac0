"""SQL of reward-model rows read outside an iteration: the list of all RMs, the labeler estimates
of the latest RM."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import RewardModel, RewardModelStatus

LABELER_ESTIMATES_KEY = "labeler_model"
"""The key of ``reward_model.metrics`` that holds a labeler model's per-labeler estimates."""


def all_in_order(session: Session) -> list[RewardModel]:
    """Every reward model, oldest (lowest id) first."""
    return list(session.scalars(select(RewardModel).order_by(RewardModel.id)))


def latest_with_labeler_estimates(session: Session, iteration_id: int | None = None) -> RewardModel | None:
    """The newest ready RM whose metrics hold labeler estimates, or None; with ``iteration_id``
    only that iteration's RMs count.

    The metrics are JSON (JSON on SQLite, JSONB on PostgreSQL), so the key is checked here rather
    than in SQL; ready RMs number one per iteration, and the newest usually has it."""
    query = (
        select(RewardModel)
        .where(RewardModel.status == RewardModelStatus.ready)
        .order_by(RewardModel.id.desc())
    )
    if iteration_id is not None:
        query = query.where(RewardModel.iteration_id == iteration_id)
    for row in session.scalars(query.execution_options(yield_per=16)):
        if isinstance((row.metrics or {}).get(LABELER_ESTIMATES_KEY), dict):
            return row
    return None
