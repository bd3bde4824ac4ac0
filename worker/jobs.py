"""Job rows: the truth about background work, whatever the broker does.

A task runs inside :func:`tracked_job`: the row goes ``running`` with a heartbeat that a thread
refreshes, progress (current / total) is written as it happens (throttled), and the row ends
``succeeded`` or ``failed`` with the reason. The CLI and the dashboard read the same row.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from server.config import Settings, get_settings
from server.db.base import utcnow
from server.db.models import Job, JobStatus
from server.db.session import Database
from server.repositories import jobs as repo


def worker_database(settings: Settings | None = None) -> Database:
    """The database as a task sees it: on SQLite every transaction begins as a writer, so that a
    task's read-then-write waits for the API's label commits instead of failing (see Database)."""
    return Database(settings or get_settings(), immediate_transactions=True)


HEARTBEAT_SECONDS = 5.0
PROGRESS_MIN_INTERVAL = 0.5
LIVE_HEARTBEAT_SECONDS = 3 * HEARTBEAT_SECONDS
"""A running job whose heartbeat is younger than this has a live worker: a second message for it
(a broker redelivery beside a reaper re-send) must not start the same work alongside."""


class JobNotClaimed(Exception):
    """A duplicate message: its job already succeeded, or a live worker is running it. The Celery
    task base class turns this into a skipped result instead of a failure."""


@dataclass
class JobHandle:
    db: Database
    job_id: int
    _last_write: float = field(default=0.0)

    def progress(self, current: int, total: int | None = None, message: str | None = None) -> None:
        """Record progress; writes at most twice a second except for the final step."""
        now = time.monotonic()
        if now - self._last_write < PROGRESS_MIN_INTERVAL and (total is None or current < total):
            return
        self._last_write = now
        values: dict[str, object] = {"current": current, "heartbeat_at": utcnow()}
        if total is not None:
            values["total"] = total
        if message is not None:
            values["message"] = message
        with self.db.session() as session:
            repo.set_fields(session, self.job_id, values)
            session.commit()

    def phase(self, name: str) -> None:
        with self.db.session() as session:
            repo.set_fields(session, self.job_id, {"phase": name, "heartbeat_at": utcnow()})
            session.commit()


def _claim(
    db: Database, kind: str, target_id: int | None, job_id: int | None, iteration_id: int | None
) -> int:
    with db.session() as session:
        # Row locks (PostgreSQL) so that of two messages for one job exactly one claims it; worker
        # transactions on SQLite begin as writers, which serialises them (worker_database).
        job = session.get(Job, job_id, with_for_update=True) if job_id is not None else None
        if job is None:
            job = repo.open_job_for_update(session, kind, target_id)
        if job is not None:
            reason = _why_not_claimable(job)
            if reason is not None:
                session.rollback()
                raise JobNotClaimed(reason)
        if job is None:
            job = Job(
                kind=kind, target_id=target_id, iteration_id=iteration_id, status=JobStatus.queued, attempts=0
            )
            session.add(job)
            session.flush()
        now = utcnow()
        job.status = JobStatus.running
        job.attempts += 1
        job.started_at = now
        job.heartbeat_at = now
        job.error = None
        session.commit()
        return job.id


def _why_not_claimable(job: Job) -> str | None:
    if job.status == JobStatus.succeeded:
        return f"job {job.id} ({job.kind} {job.target_id}) already succeeded; nothing to do"
    if job.status == JobStatus.running and job.heartbeat_at is not None:
        age = (utcnow() - job.heartbeat_at).total_seconds()
        if age < LIVE_HEARTBEAT_SECONDS:
            return f"job {job.id} ({job.kind} {job.target_id}) is running on a live worker (heartbeat {age:.1f} s ago)"
    return None


def _finish(db: Database, job_id: int, status: JobStatus, error: str | None) -> None:
    with db.session() as session:
        job = session.get(Job, job_id)
        assert job is not None
        job.status = status
        job.error = error
        job.finished_at = utcnow()
        if status == JobStatus.succeeded and job.total is not None:
            job.current = job.total
        session.commit()


@contextmanager
def tracked_job(
    db: Database,
    kind: str,
    target_id: int | None,
    *,
    job_id: int | None = None,
    iteration_id: int | None = None,
    heartbeat_seconds: float = HEARTBEAT_SECONDS,
) -> Iterator[JobHandle]:
    """Run work as the job row ``(kind, target_id)`` (or ``job_id``), heartbeat included.

    Raises :class:`JobNotClaimed`, before any work, when the job already succeeded or a live
    worker runs it."""
    claimed = _claim(db, kind, target_id, job_id, iteration_id)
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(heartbeat_seconds):
            with db.session() as session:
                repo.set_fields(session, claimed, {"heartbeat_at": utcnow()})
                session.commit()

    thread = threading.Thread(target=beat, name=f"heartbeat-job-{claimed}", daemon=True)
    thread.start()
    try:
        yield JobHandle(db, claimed)
    except BaseException as exc:
        stop.set()
        thread.join()
        reason = f"{exc.__class__.__name__}: {exc}".strip()
        _finish(db, claimed, JobStatus.failed, (reason + "\n" + traceback.format_exc(limit=8))[:4000])
        raise
    stop.set()
    thread.join()
    _finish(db, claimed, JobStatus.succeeded, None)
