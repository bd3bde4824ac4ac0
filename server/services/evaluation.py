"""Evaluation of an iteration that fine-tuned policies: its eval batch (fine-tuned against
original trajectories, labelled on the labeling page) and the analysis job that reads the labels
(``worker/evaluation.py``)."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy.orm import Session

from server.config import Settings
from server.db.base import utcnow
from server.db.models import (
    FINETUNED_KINDS,
    BatchPurpose,
    Iteration,
    IterationStatus,
    Job,
    JobStatus,
    Policy,
    PolicyKind,
    VideoStatus,
)
from server.db.session import begin_write
from server.jobs import enqueue_after_commit
from server.repositories import batches as batches_repo
from server.repositories import iterations as repo
from server.repositories import jobs as jobs_repo
from server.schemas.iterations import EvaluateAccepted, EvaluateRequest
from server.services.errors import Conflict
from server.services.iterations import get_iteration

EVALUATE_TASK = "iteration.evaluate"

EVALUABLE_PHASES = ("labeling", "training_rm", "done")


def evaluation_pairs(
    session: Session, iteration: Iteration, pairs_per_task: int | None = None
) -> list[tuple[str, int, int]]:
    """Eval pairs ``(task, fine-tuned trajectory, original trajectory)`` of an iteration (docs/results.md).

    Each fine-tuned policy (``FINETUNED_KINDS``) is paired with the ``original`` policy at the root of its parent
    chain: its k-th collected trajectory (of its selected checkpoint) against the k-th of the
    ancestor (of the ancestor iteration's selected checkpoint), k the rollout index; a rollout
    whose video is not ready on either side is skipped, not shifted. Per task at most
    ``pairs_per_task``, taken rollout by rollout across the seeds (rollout 0 of every seed first).
    """
    finetuned = sorted(
        (p for p in repo.policies_of(session, iteration.id) if p.kind in FINETUNED_KINDS),
        key=lambda p: (p.seed, p.id),
    )
    per_task: dict[str, list[list[tuple[int, int] | None]]] = {}
    for policy in finetuned:
        root = repo.root_original(session, policy)
        own_checkpoint = repo.selected_checkpoint_id(session, policy)
        root_checkpoint = repo.selected_checkpoint_id(session, root)
        if root.kind != PolicyKind.original or own_checkpoint is None or root_checkpoint is None:
            continue
        own = repo.trajectories_of_checkpoints(session, [own_checkpoint])
        theirs = repo.trajectories_of_checkpoints(session, [root_checkpoint])
        per_task.setdefault(policy.task, []).append(
            [
                (mine.id, other.id)
                if mine.video_status == VideoStatus.ready and other.video_status == VideoStatus.ready
                else None
                for mine, other in zip(own, theirs, strict=False)
            ]
        )
    tasks = [t for t in iteration.config.get("tasks", []) if t in per_task]
    tasks += sorted(set(per_task) - set(tasks))
    pairs: list[tuple[str, int, int]] = []
    for task in tasks:
        seeds = per_task[task]
        chosen: list[tuple[str, int, int]] = []
        for k in range(max((len(rollouts) for rollouts in seeds), default=0)):
            for rollouts in seeds:
                pair = rollouts[k] if k < len(rollouts) else None
                if pair is not None and (pairs_per_task is None or len(chosen) < pairs_per_task):
                    chosen.append((task, *pair))
        pairs += chosen
    return pairs


def _finetuned_policies(session: Session, iteration_id: int) -> list[Policy]:
    return [p for p in repo.policies_of(session, iteration_id) if p.kind in FINETUNED_KINDS]


def evaluate(
    session: Session,
    settings: Settings,
    iteration_id: int,
    body: EvaluateRequest | None = None,
    created_by_id: int | None = None,
) -> EvaluateAccepted:
    """Create the iteration's eval batch (fine-tuned vs original trajectories, for the labeling
    page) and send the analysis job. Idempotent: a second call returns the same batch and job, and
    sends the job again when it failed, was cancelled or lost its worker (stale heartbeat)."""
    body = body or EvaluateRequest()
    begin_write(session)
    iteration = get_iteration(session, iteration_id, for_update=True)
    if iteration.status in (IterationStatus.failed, IterationStatus.cancelled):
        raise Conflict(
            f"iteration {iteration_id} is {iteration.status}: its trajectories cannot be evaluated"
        )
    if not _finetuned_policies(session, iteration.id):
        raise Conflict(
            f"iteration {iteration_id} has no fine-tuned policies: iteration {iteration.index} trained "
            "originals only; evaluate an iteration that fine-tuned them"
        )
    if iteration.phase not in EVALUABLE_PHASES:
        raise Conflict(
            f"iteration {iteration_id} has not rendered its trajectories yet (phase {iteration.phase}); "
            "evaluate it once it reaches labeling"
        )
    batch = repo.eval_batch_of(session, iteration.id)
    if batch is None:
        pairs = evaluation_pairs(session, iteration, body.pairs_per_task)
        if not pairs:
            raise Conflict(
                f"iteration {iteration_id}: no fine-tuned and original trajectories with ready videos to pair"
            )
        labels_per_pair = body.labels_per_pair or int(iteration.config.get("labels_per_pair", 1))
        batch = batches_repo.add_with_pairs(
            session,
            BatchPurpose.eval,
            labels_per_pair,
            [(task, a, b, None) for task, a, b in pairs],
            created_by_id,
            iteration.id,
        )
    job = jobs_repo.latest_of_iteration(session, iteration.id, EVALUATE_TASK, iteration.id)
    stale_before = utcnow() - timedelta(seconds=settings.stale_job_seconds)
    if job is None:
        job = Job(
            kind=EVALUATE_TASK,
            target_id=iteration.id,
            iteration_id=iteration.id,
            status=JobStatus.queued,
            created_at=utcnow(),
        )
        session.add(job)
        session.flush()
        enqueue_after_commit(session, settings, EVALUATE_TASK, iteration.id, job.id)
    elif job.status in (JobStatus.failed, JobStatus.cancelled) or (
        job.status == JobStatus.running and job.heartbeat_at is not None and job.heartbeat_at < stale_before
    ):
        lines = (job.error or "").strip().splitlines()
        reason = lines[0][:300] if lines else f"{job.status.value}, last heartbeat {job.heartbeat_at}"
        job.status = JobStatus.queued
        job.queued_at = utcnow()
        job.message = f"sent again by a second evaluate after attempt {job.attempts}: {reason}"
        enqueue_after_commit(session, settings, EVALUATE_TASK, iteration.id, job.id)
    result = EvaluateAccepted(iteration_id=iteration.id, batch_id=batch.id, size=batch.size, job_id=job.id)
    session.commit()
    return result
