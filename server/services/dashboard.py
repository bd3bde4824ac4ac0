"""What the admin dashboard shows besides the iteration report: learning-curve data, labeler
throughput and the per-iteration summary columns of the ``/admin`` list (docs/iterations.md).

The report itself (preference, success, consistency, diversity) is ``server.services.reports``;
nothing here recomputes it.
"""

from __future__ import annotations

import hashlib
import json
from collections import defaultdict
from collections.abc import Iterable
from datetime import datetime, timedelta
from typing import Any

from pydantic import BaseModel
from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import BatchPurpose, Iteration, Policy, TrainingMetric
from server.repositories import iterations as iterations_repo
from server.repositories import labels as labels_repo
from server.repositories import policies as policies_repo
from server.services import plots
from server.services.errors import NotFound

THROUGHPUT_WINDOW = timedelta(hours=1)
BREAK_AFTER = timedelta(minutes=10)
"""A gap between two labels of one labeler longer than this is a break, not labeling time."""


class LabelerThroughput(BaseModel):
    labeler_id: int
    username: str
    labels: int
    """Labels on this iteration's batches (train and eval)."""
    last_hour: int
    per_hour: float | None
    """Labels per hour of labeling: gaps between consecutive labels up to ``BREAK_AFTER`` count as
    labeling time, longer ones as breaks; ``None`` before the second label."""
    last_label_at: datetime | None


class Throughput(BaseModel):
    iteration_id: int
    window_minutes: int
    labels: int
    last_hour: int
    """Labels of every labeler in the last ``window_minutes``."""
    labelers: list[LabelerThroughput]


class LabelCount(BaseModel):
    labels_in: int
    wanted: int


class IterationSummary(BaseModel):
    """The extra columns of the ``/admin`` list."""

    train: LabelCount
    eval: LabelCount | None
    val_accuracy: float | None


def val_accuracy(metrics: dict[str, Any] | None) -> float | None:
    """The RM's validation accuracy as the report states it (``metrics.val_pair_accuracy``: the
    preferred trajectory gets the higher mean reward); ``None`` before training."""
    return plots.finite((metrics or {}).get("val_pair_accuracy"))


def _iteration(session: Session, iteration_id: int) -> Iteration:
    iteration = iterations_repo.by_id(session, iteration_id)
    if iteration is None:
        raise NotFound(f"iteration {iteration_id} does not exist")
    return iteration


def _curve_policies(session: Session, iteration_id: int) -> tuple[list[Policy], list[Policy]]:
    """``(policies of the iteration, their parents trained in earlier iterations)``."""
    own = iterations_repo.policies_of(session, iteration_id)
    own_ids = {p.id for p in own}
    parent_ids = {p.parent_id for p in own if p.parent_id is not None} - own_ids
    parents = policies_repo.by_ids(session, parent_ids)
    return own, parents


def learning_curves_etag(session: Session, iteration_id: int) -> str | None:
    """A tag that changes whenever a metrics row of the plotted policies is written; ``None`` when
    there is nothing to plot. Cheap: one aggregate query, no rows loaded."""
    _iteration(session, iteration_id)
    own, parents = _curve_policies(session, iteration_id)
    ids = sorted(p.id for p in own + parents)
    if not ids:
        return None
    count, last_id = policies_repo.metrics_version(session, ids)
    if not count:
        return None
    key = f"curves:{plots.PLOTS_VERSION}:{iteration_id}:{ids}:{count}:{last_id}"
    return hashlib.sha256(key.encode()).hexdigest()[:20]


def learning_curves(session: Session, iteration_id: int) -> tuple[list[str], list[plots.Curve]]:
    """``(tasks, curves)``: one curve per policy of the iteration, plus the parents of fine-tuned
    policies (``earlier``), each child shifted to start where its parent's curve ends."""
    iteration = _iteration(session, iteration_id)
    own, parents = _curve_policies(session, iteration_id)
    policies = own + parents
    own_ids = {p.id for p in own}
    rows: dict[int, list[TrainingMetric]] = defaultdict(list)
    for row in policies_repo.metrics_of(session, [p.id for p in policies]):
        if row.policy_id is not None:  # every row of these policies has one
            rows[row.policy_id].append(row)
    last_step = {pid: metrics[-1].step for pid, metrics in rows.items() if metrics}
    keys = [key for key, _ in plots.CURVE_ROWS]
    curves = []
    for policy in policies:
        metrics = rows.get(policy.id, [])
        if not metrics:
            continue
        earlier = policy.id not in own_ids
        offset = 0 if earlier or policy.parent_id is None else last_step.get(policy.parent_id, 0)
        curves.append(
            plots.Curve(
                policy_id=policy.id,
                task=policy.task,
                kind=policy.kind.value,
                steps=[m.step for m in metrics],
                values={key: [m.values.get(key) for m in metrics] for key in keys},
                offset=offset,
                earlier=earlier,
            )
        )
    tasks = list(iteration.config.get("tasks") or dict.fromkeys(p.task for p in own))
    return tasks, curves


def _per_hour(times: list[datetime]) -> float | None:
    gaps = [(b - a).total_seconds() for a, b in zip(times, times[1:], strict=False)]
    working = [g for g in gaps if g <= BREAK_AFTER.total_seconds()]
    seconds = sum(working)
    if not working or seconds <= 0:
        return None
    return len(working) / seconds * 3600.0


def throughput(session: Session, iteration_id: int, now: datetime | None = None) -> Throughput:
    """Labels on the iteration's batches (train and eval): in the last hour, and per labeler."""
    _iteration(session, iteration_id)
    now = now or utcnow()
    since = now - THROUGHPUT_WINDOW
    names: dict[int, str] = {}
    times: dict[int, list[datetime]] = defaultdict(list)
    for labeler_id, username, created_at in labels_repo.iteration_label_times(session, iteration_id):
        names[labeler_id] = username
        times[labeler_id].append(created_at)
    labelers = [
        LabelerThroughput(
            labeler_id=labeler_id,
            username=names[labeler_id],
            labels=len(stamps),
            last_hour=sum(1 for t in stamps if t >= since),
            per_hour=_per_hour(stamps),
            last_label_at=stamps[-1],
        )
        for labeler_id, stamps in times.items()
    ]
    labelers.sort(key=lambda row: (-row.last_hour, -row.labels, row.username))
    return Throughput(
        iteration_id=iteration_id,
        window_minutes=int(THROUGHPUT_WINDOW.total_seconds() // 60),
        labels=sum(row.labels for row in labelers),
        last_hour=sum(row.last_hour for row in labelers),
        labelers=labelers,
    )


def summaries(session: Session, iterations: Iterable[Any]) -> dict[int, IterationSummary]:
    """Labels in / wanted of each iteration's train and eval batches and its RM's validation
    accuracy, for the ``/admin`` list (repeat pairs are not part of what a batch wants). Before the
    train batch exists: 0 of ``pairs_per_batch * labels_per_pair``, as in the report.
    ``iterations``: rows or ``IterationPublic`` (``id`` and ``config``)."""
    iterations = list(iterations)
    ids = [it.id for it in iterations]
    if not ids:
        return {}
    batches = iterations_repo.train_eval_batches_of(session, ids)
    counts: dict[tuple[int, BatchPurpose], LabelCount] = {}
    for iteration_id, purpose, batch_id in batches:
        if (iteration_id, purpose) not in counts:  # the first one, as the report and progress read it
            labels_in, wanted = iterations_repo.label_counts(session, batch_id)
            counts[(iteration_id, purpose)] = LabelCount(labels_in=labels_in, wanted=wanted)
    out = {}
    for it in iterations:
        config = it.config or {}
        planned = int(config.get("pairs_per_batch", 0)) * int(config.get("labels_per_pair", 1))
        reward_model = iterations_repo.reward_model_of(session, it.id)
        out[it.id] = IterationSummary(
            train=counts.get((it.id, BatchPurpose.train), LabelCount(labels_in=0, wanted=planned)),
            eval=counts.get((it.id, BatchPurpose.eval)),
            val_accuracy=val_accuracy(reward_model.metrics) if reward_model is not None else None,
        )
    return out


def consistency_points(consistency: Iterable[Any]) -> list[plots.ConsistencyPoint]:
    """The report's per-policy consistency rows (``PolicyConsistency``) as plot points."""
    return [
        plots.ConsistencyPoint(
            policy_id=row.policy_id, task=row.task, kind=row.kind, c_hf=row.c_hf, rm_score=row.rm_score
        )
        for row in consistency
    ]


def consistency_etag(points: list[plots.ConsistencyPoint]) -> str | None:
    """A tag of the plotted values; ``None`` when no point has both c_HF and an RM score."""
    usable = [
        [p.policy_id, p.task, p.kind, p.c_hf, p.rm_score]
        for p in points
        if plots.finite(p.c_hf) is not None and plots.finite(p.rm_score) is not None
    ]
    if not usable:
        return None
    key = f"consistency:{plots.PLOTS_VERSION}:{json.dumps(usable)}"
    return hashlib.sha256(key.encode()).hexdigest()[:20]
