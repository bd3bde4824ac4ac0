"""An iteration's jobs: the Celery task kinds, their arguments, and the dispatch rules the phases of
``worker.orchestrator`` share.

A phase asks :func:`phase_job` for the job of ``(kind, target_id)``: it exists at most once per
iteration, and a new one is queued in the step's outbox, sent only after the transaction
committed. :func:`settled` tells whether the phase's jobs all succeeded, sends a failed one again
until ``max_attempts`` (config, default :data:`DEFAULT_MAX_ATTEMPTS`), and past that raises
:class:`IterationFailed` with the job's reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import Iteration, Job, JobStatus, Policy
from server.jobs import GPU_QUEUE
from server.repositories import jobs as jobs_repo
from worker.evaluation import EVALUATE

Send = Callable[..., None]
"""``send(task_name, *args[, queue=name])``: sends a Celery task by name, to the task name's queue
unless ``queue`` is given (``server.jobs.send_now`` in workers)."""
Outbox = list[tuple[str, tuple[Any, ...], str | None]]
"""``(task_name, args, queue)`` of the messages to send once the transaction committed; queue None
is the task name's."""

TRAIN_POLICY = "ppo.train_policy"
COLLECT = "sim.collect_trajectories"
RENDER = "sim.render_trajectory"
TRAIN_RM = "rm.train"
SELECT_PAIRS = "rm.select_pairs"
PHASE_JOB_KIND = {
    "training_policies": TRAIN_POLICY,
    "collecting": COLLECT,
    "rendering": RENDER,
    "training_rm": TRAIN_RM,
}
DEFAULT_MAX_ATTEMPTS = 3
RESENDABLE = (TRAIN_POLICY, COLLECT, RENDER, TRAIN_RM, SELECT_PAIRS, EVALUATE)
"""Job kinds whose task is ``task(target_id, job_id, ...)``: the reaper can send them again."""


class IterationFailed(Exception):
    pass


@dataclass
class Step:
    """One call of ``advance_iteration``: its session, the locked iteration, the messages to send."""

    session: Session
    iteration: Iteration
    outbox: Outbox = field(default_factory=list)

    @property
    def config(self) -> dict[str, Any]:
        return self.iteration.config

    @property
    def max_attempts(self) -> int:
        return int(self.config.get("max_attempts", DEFAULT_MAX_ATTEMPTS))


def asks_for_cuda(device: object) -> bool:
    """Whether a config's ``device`` ("cpu", "cuda", "cuda:N") names a CUDA device."""
    return isinstance(device, str) and device.split(":", 1)[0] == "cuda"


def job_queue(session: Session, job: Job, config: dict[str, Any]) -> str | None:
    """``gpu`` for a training job whose config asks for a CUDA device, else None (the task name's
    queue): a PPO job by its policy's config (the PPO config the worker trains with, a fine-tune's
    merged one included: ``device``, or ``sim_backend`` "warp" on a CUDA ``sim_device``), an RM
    job (train or the warm-up of pair selection) by the iteration's ``rm.device``."""
    if job.kind == TRAIN_POLICY:
        policy = session.get(Policy, job.target_id)
        ppo = (policy.config or {}) if policy is not None else {}
        if ppo.get("sim_backend") == "warp" and asks_for_cuda(ppo.get("sim_device", "cuda")):
            return GPU_QUEUE
        device = ppo.get("device")
    elif job.kind in (TRAIN_RM, SELECT_PAIRS):
        device = (config.get("rm") or {}).get("device")
    else:
        return None
    return GPU_QUEUE if asks_for_cuda(device) else None


def job_message(
    session: Session, job: Job, config: dict[str, Any]
) -> tuple[str, tuple[Any, ...], str | None]:
    """The outbox entry that (re)sends ``job``: its task name, arguments and queue."""
    return job.kind, task_args(job, config), job_queue(session, job, config)


def task_args(job: Job, config: dict[str, Any]) -> tuple[Any, ...]:
    """The arguments of the job's Celery task: ``(target_id, job_id, *extra)``."""
    if job.kind == COLLECT and job.iteration_id is not None:
        # The iteration renders in its own phase, so the collection does not queue clips.
        return (
            job.target_id,
            job.id,
            int(config.get("rollouts_per_checkpoint", 5)),
            bool(config.get("collect_deterministic", True)),
            False,
        )
    return (job.target_id, job.id)


def phase_job(step: Step, kind: str, target_id: int, message: str | None = None) -> Job:
    """The iteration's job for ``(kind, target_id)``; created and queued for sending when new."""
    job = jobs_repo.latest_of_iteration(step.session, step.iteration.id, kind, target_id)
    if job is None:
        job = Job(
            kind=kind,
            target_id=target_id,
            iteration_id=step.iteration.id,
            status=JobStatus.queued,
            message=message,
            created_at=utcnow(),
        )
        step.session.add(job)
        step.session.flush()
        step.outbox.append(job_message(step.session, job, step.config))
    return job


def settled(step: Step, jobs: list[Job]) -> bool:
    """True when every job succeeded; sends failed ones again up to the retry limit; raises
    IterationFailed with the job's reason past it."""
    done = True
    for job in jobs:
        if job.status == JobStatus.succeeded:
            continue
        done = False
        if job.status in (JobStatus.failed, JobStatus.cancelled):
            reason = (job.error or job.status.value).strip().splitlines()[0][:500]
            if job.attempts >= step.max_attempts or job.status == JobStatus.cancelled:
                raise IterationFailed(
                    f"job {job.id} ({job.kind} {job.target_id}) failed after {job.attempts} attempt(s): {reason}"
                )
            job.status = JobStatus.queued
            job.queued_at = utcnow()
            job.message = f"sent again after attempt {job.attempts} failed: {reason}"
            step.outbox.append(job_message(step.session, job, step.config))
    return done


def send_all(send: Send, outbox: Outbox) -> None:
    """Send the outbox's messages in order."""
    for name, args, queue in outbox:
        if queue is None:
            send(name, *args)
        else:
            send(name, *args, queue=queue)
