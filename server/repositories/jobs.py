"""SQL of job rows: claiming, progress and heartbeats (worker), the reaper's search (orchestrator),
cancelling an iteration's open jobs (API)."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from datetime import datetime

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session

from server.db.models import Job, JobStatus


def set_fields(session: Session, job_id: int, values: Mapping[str, object]) -> None:
    """Write ``values`` (column -> value) into job ``job_id`` without loading it."""
    session.execute(update(Job).where(Job.id == job_id).values(**values))


def open_job_for_update(session: Session, kind: str, target_id: int | None) -> Job | None:
    """The oldest queued or running job of ``(kind, target_id)``, row-locked (PostgreSQL), or None."""
    return session.scalars(
        select(Job)
        .where(
            Job.kind == kind,
            Job.target_id == target_id,
            Job.status.in_([JobStatus.queued, JobStatus.running]),
        )
        .order_by(Job.id)
        .with_for_update()
    ).first()


def latest_of_iteration(session: Session, iteration_id: int, kind: str, target_id: int) -> Job | None:
    """The newest job of ``(kind, target_id)`` that belongs to the iteration, or None."""
    return session.scalars(
        select(Job)
        .where(Job.iteration_id == iteration_id, Job.kind == kind, Job.target_id == target_id)
        .order_by(Job.id.desc())
        .limit(1)
    ).first()


def stale(
    session: Session,
    kinds: Collection[str],
    *,
    stale_before: datetime,
    queued_before: datetime,
    iteration_id: int | None = None,
) -> list[Job]:
    """Jobs of ``kinds`` running with a heartbeat older than ``stale_before``, or still queued
    since before ``queued_before`` (optionally of one iteration), oldest first."""
    query = select(Job).where(
        Job.kind.in_(kinds),
        or_(
            and_(Job.status == JobStatus.running, Job.heartbeat_at < stale_before),
            and_(Job.status == JobStatus.queued, Job.queued_at < queued_before),
        ),
    )
    if iteration_id is not None:
        query = query.where(Job.iteration_id == iteration_id)
    return list(session.scalars(query.order_by(Job.id)))


def cancel_open_of_iteration(session: Session, iteration_id: int, error: str, now: datetime) -> None:
    """Mark the iteration's queued and running jobs cancelled with ``error``, finished at ``now``."""
    session.execute(
        update(Job)
        .where(Job.iteration_id == iteration_id, Job.status.in_((JobStatus.queued, JobStatus.running)))
        .values(status=JobStatus.cancelled, error=error, finished_at=now)
    )
