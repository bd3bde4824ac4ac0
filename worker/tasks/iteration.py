"""Celery tasks of the iteration loop (queue ``sim``): the orchestrator and its triggers.

The orchestrator is stateless and idempotent, so it may run as often as anyone likes. It runs:
- after every task that worked on an iteration's job row finishes, failed or not (``task_postrun``);
- when a worker starts (``worker_ready``): an iteration whose worker died resumes when one returns;
- every ``ITERATION_POLL_SECONDS`` from Celery beat (``celery -A worker.celery_app beat`` or a
  worker with ``-B``): the reaper's clock, and what notices that a batch has all its labels (labels
  arrive through the API, which sends nothing per label).
"""

from __future__ import annotations

from typing import Any

from celery.signals import task_postrun, worker_ready

from server.config import get_settings
from server.db.models import Job
from server.jobs import send_now
from worker.celery_app import app
from worker.jobs import worker_database
from worker.orchestrator import RESENDABLE, advance_iteration, reap_stale_jobs, tick

ITERATION_POLL_SECONDS = get_settings().iteration_poll_seconds
STALE_JOB_SECONDS = get_settings().stale_job_seconds
QUEUED_JOB_SECONDS = get_settings().queued_job_seconds

app.conf.beat_schedule = {
    **(app.conf.beat_schedule or {}),
    "iteration-tick": {"task": "iteration.tick", "schedule": ITERATION_POLL_SECONDS},
}


def _send(name: str, *args: Any, queue: str | None = None) -> None:
    send_now(get_settings(), name, *args, queue=queue)


@app.task(name="iteration.advance", acks_late=True)
def advance(iteration_id: int) -> dict[str, object]:
    """Reap this iteration's stale jobs, then move it as far as its rows allow."""
    db = worker_database()
    try:
        reaped = reap_stale_jobs(
            db,
            _send,
            stale_seconds=STALE_JOB_SECONDS,
            queued_seconds=QUEUED_JOB_SECONDS,
            iteration_id=iteration_id,
        )
        phase = advance_iteration(db, iteration_id, _send)
        return {"iteration_id": iteration_id, "phase": phase, "reaped": [r.job_id for r in reaped]}
    finally:
        db.dispose()


@app.task(name="iteration.tick", acks_late=True)
def poll() -> dict[str, object]:
    """Reap every stale job and advance every unfinished iteration."""
    db = worker_database()
    try:
        phases = tick(db, _send, stale_seconds=STALE_JOB_SECONDS, queued_seconds=QUEUED_JOB_SECONDS)
        return {str(k): v for k, v in phases.items()}
    finally:
        db.dispose()


@task_postrun.connect
def _advance_after_job(sender: Any = None, args: Any = None, kwargs: Any = None, **_: Any) -> None:
    name = getattr(sender, "name", "")
    if name not in RESENDABLE:
        return
    job_id = (kwargs or {}).get("job_id")
    if job_id is None and args is not None and len(args) > 1:
        job_id = args[1]
    if job_id is None:
        return
    db = worker_database()
    try:
        with db.session() as session:
            job = session.get(Job, int(job_id))
            iteration_id = job.iteration_id if job is not None else None
    finally:
        db.dispose()
    if iteration_id is not None:
        _send("iteration.advance", iteration_id)


@worker_ready.connect
def _resume_on_start(**_: Any) -> None:
    _send("iteration.tick")
