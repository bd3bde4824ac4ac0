"""The reaper: jobs that lost their worker or their message are sent again, or failed.

A ``running`` job whose heartbeat is older than ``stale_seconds`` lost its worker (the embedded
broker never redelivers its message); it is sent again up to the retry limit, then marked failed
with the reason. A ``queued`` job whose message went out more than ``queued_seconds`` ago is sent
again too: its message was lost (the sender died between commit and send, or the broker lost it),
or it waits behind busy workers, and then the extra copy finds the job running or done and does
nothing (``worker.jobs.JobNotClaimed``).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from server.db.base import utcnow
from server.db.models import Iteration, IterationStatus, JobStatus
from server.db.session import Database, begin_write
from server.repositories import jobs as jobs_repo
from worker.iteration_jobs import DEFAULT_MAX_ATTEMPTS, RESENDABLE, Outbox, Send, job_message, send_all

STALE_SECONDS = 60.0
"""A running job whose heartbeat (every 5 s) is this old has lost its worker."""
QUEUED_SECONDS = 600.0
"""A queued job whose message went out this long ago is sent again (the message may be lost)."""
STOPPED = (IterationStatus.cancelled, IterationStatus.failed)
"""Iteration statuses that want no more work: the reaper leaves their jobs alone."""


@dataclass(frozen=True)
class Reaped:
    job_id: int
    resent: bool
    reason: str


def reap_stale_jobs(
    db: Database,
    send: Send,
    *,
    stale_seconds: float = STALE_SECONDS,
    queued_seconds: float = QUEUED_SECONDS,
    iteration_id: int | None = None,
    now: datetime | None = None,
) -> list[Reaped]:
    """Send again (or, past the retry limit, fail with the reason) every running job whose heartbeat
    stopped more than ``stale_seconds`` ago, and send again every job still queued more than
    ``queued_seconds`` after its message went out. Jobs of cancelled and failed iterations are
    left alone; a done iteration still runs its evaluation job."""
    now = now or utcnow()
    stale_before = now - timedelta(seconds=stale_seconds)
    queued_before = now - timedelta(seconds=queued_seconds)
    reaped: list[Reaped] = []
    outbox: Outbox = []
    with db.session() as session:
        begin_write(session)
        stale = jobs_repo.stale(
            session,
            RESENDABLE,
            stale_before=stale_before,
            queued_before=queued_before,
            iteration_id=iteration_id,
        )
        for job in stale:
            iteration = session.get(Iteration, job.iteration_id) if job.iteration_id else None
            if iteration is not None and iteration.status in STOPPED:
                continue
            config = iteration.config if iteration is not None else {}
            limit = int(config.get("max_attempts", DEFAULT_MAX_ATTEMPTS))
            beat = job.heartbeat_at.isoformat(timespec="seconds") if job.heartbeat_at else "never"
            if job.status == JobStatus.queued or job.attempts < limit:
                if job.status == JobStatus.queued:  # queued_at < queued_before, so it is set
                    waited = (now - job.queued_at).total_seconds()
                    job.message = f"still queued {waited:.0f} s after its message was sent; sent again"
                else:
                    job.message = (
                        f"heartbeat stopped (last {beat}); sent again after attempt {job.attempts} of {limit}"
                    )
                job.status, job.queued_at = JobStatus.queued, now
                outbox.append(job_message(session, job, config))
                reaped.append(Reaped(job.id, True, job.message))
            else:
                job.status = JobStatus.failed
                job.error = (
                    f"worker lost: heartbeat stopped (last {beat}) on attempt {job.attempts} of {limit}"
                )
                job.finished_at = utcnow()
                reaped.append(Reaped(job.id, False, job.error))
        session.commit()
    send_all(send, outbox)
    return reaped
