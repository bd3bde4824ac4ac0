"""The iteration state machine (docs/iterations.md): rows in, jobs out, no memory between calls.

``advance_iteration`` reads an iteration's rows, settles the jobs of its current phase (a failed
job is sent again until ``max_attempts``, then the iteration fails with the job's reason), creates
the jobs of the phase when none exist yet, and moves to the next phase when all of them
succeeded. It holds the iteration's row lock (SQLite: the write lock) while it decides, and sends
the Celery messages only after that transaction committed, so running it twice, or concurrently,
creates nothing twice.

Phases: ``training_policies`` (Alg. 1: one policy after the other within a task, tasks side by
side) -> ``collecting`` (the last kept checkpoint of each policy, else its best evaluated one,
else its last, recorded) -> ``rendering`` -> ``labeling`` (a train batch of cross-policy pairs of the same task)
-> ``training_rm`` -> ``done``.

``reap_stale_jobs`` is the reaper: a ``running`` job whose heartbeat is older than
``stale_seconds`` lost its worker (the embedded broker never redelivers its message); it is sent
again up to the retry limit, then marked failed with the reason. A ``queued`` job whose message
went out more than ``queued_seconds`` ago is sent again too: its message was lost (the sender
died between commit and send, or the broker lost it), or it waits behind busy workers, and then
the extra copy finds the job running or done and does nothing (``worker.jobs.JobNotClaimed``).
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import (
    BatchPurpose,
    Checkpoint,
    Iteration,
    IterationStatus,
    Job,
    JobStatus,
    Policy,
    PolicyKind,
    RewardModel,
    RewardModelStatus,
)
from server.db.session import Database, begin_write
from server.repositories import batches as batches_repo
from server.repositories import iterations as repo
from server.repositories import jobs as jobs_repo
from worker.evaluation import EVALUATE

Send = Callable[..., None]
"""``send(task_name, *args)``: sends a Celery task by name (``server.jobs.send_now`` in workers)."""

PHASES = ("training_policies", "collecting", "rendering", "labeling", "training_rm", "done")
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
STALE_SECONDS = 60.0
"""A running job whose heartbeat (every 5 s) is this old has lost its worker."""
QUEUED_SECONDS = 600.0
"""A queued job whose message went out this long ago is sent again (the message may be lost)."""
DEFAULT_MAX_ATTEMPTS = 3
STOPPED = (IterationStatus.cancelled, IterationStatus.failed)
"""Iteration statuses that want no more work: the reaper leaves their jobs alone."""
RESENDABLE = (TRAIN_POLICY, COLLECT, RENDER, TRAIN_RM, SELECT_PAIRS, EVALUATE)
"""Job kinds whose task is ``task(target_id, job_id, ...)``: the reaper can send them again."""


class IterationFailed(Exception):
    pass


@dataclass
class _Step:
    session: Session
    iteration: Iteration
    outbox: list[tuple[str, tuple[Any, ...]]] = field(default_factory=list)

    @property
    def config(self) -> dict[str, Any]:
        return self.iteration.config

    @property
    def max_attempts(self) -> int:
        return int(self.config.get("max_attempts", DEFAULT_MAX_ATTEMPTS))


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


def _job(step: _Step, kind: str, target_id: int, message: str | None = None) -> Job:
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
        step.outbox.append((kind, task_args(job, step.config)))
    return job


def _settled(step: _Step, jobs: list[Job]) -> bool:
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
            step.outbox.append((job.kind, task_args(job, step.config)))
    return done


BUDGET_KEYS = ("env_steps", "total_iterations")


def finetune_ppo_config(ppo: dict[str, Any], finetune_ppo: dict[str, Any]) -> dict[str, Any]:
    """The iteration's ``ppo`` under its ``finetune_ppo``; a budget given in ``finetune_ppo`` (in env
    steps or iterations) replaces the originals' budget instead of sitting beside it."""
    base = dict(ppo)
    if any(key in finetune_ppo for key in BUDGET_KEYS):
        for key in BUDGET_KEYS:
            base.pop(key, None)
    return {**base, **finetune_ppo}


def _create_policies(step: _Step) -> None:
    """Iteration 1: tasks x seeds from scratch. Later: one rm_finetuned child per parent policy,
    starting from the checkpoint the parent iteration selected for the parent (see
    `worker.policies.finetune_start`), rewarded by the parent iteration's RM."""
    import sim

    iteration, config = step.iteration, step.config
    unknown = sorted(set(config["tasks"]) - set(sim.list_tasks()))
    if unknown:
        raise IterationFailed(f"unknown task(s) {', '.join(unknown)}; known: {', '.join(sim.list_tasks())}")
    ppo = dict(config.get("ppo", {}))
    if iteration.parent_id is None:
        for task in config["tasks"]:
            for seed in range(int(config["seeds_per_task"])):
                step.session.add(
                    Policy(
                        iteration_id=iteration.id,
                        task=task,
                        seed=seed,
                        kind=PolicyKind.original,
                        name=f"{task}-it{iteration.index}-s{seed}",
                        config=ppo,
                        created_at=utcnow(),
                    )
                )
        return
    reward_model = repo.reward_model_of(step.session, iteration.parent_id)
    if reward_model is None or reward_model.status != RewardModelStatus.ready:
        raise IterationFailed(f"parent iteration {iteration.parent_id} has no ready reward model")
    parents = [p for p in repo.policies_of(step.session, iteration.parent_id) if p.task in config["tasks"]]
    missing = sorted(set(config["tasks"]) - {p.task for p in parents})
    if missing:
        raise IterationFailed(
            f"parent iteration {iteration.parent_id} has no policies of {', '.join(missing)}"
        )
    for parent in parents:
        step.session.add(
            Policy(
                iteration_id=iteration.id,
                task=parent.task,
                seed=parent.seed,
                kind=PolicyKind.rm_finetuned,
                name=f"{parent.task}-it{iteration.index}-s{parent.seed}-rm",
                parent_id=parent.id,
                config={
                    **finetune_ppo_config(ppo, config.get("finetune_ppo", {})),
                    "reward_model_id": reward_model.id,
                    "finetune": dict(config.get("finetune", {})),
                },
                created_at=utcnow(),
            )
        )


def _training_policies(step: _Step) -> bool:
    policies = repo.policies_of(step.session, step.iteration.id)
    by_set: dict[tuple[str, str], list[Policy]] = {}
    for policy in policies:
        by_set.setdefault((policy.task, policy.kind.value), []).append(policy)
    done = True
    for members in by_set.values():
        # Alg. 1: a policy is trained against the finished ones of its set, so one at a time.
        for policy in members:
            job = _job(step, TRAIN_POLICY, policy.id)
            if not _settled(step, [job]):
                done = False
                break
    return done


def select_checkpoint(checkpoints: list[Checkpoint]) -> tuple[Checkpoint, str | None]:
    """The checkpoint of one policy (``checkpoints`` oldest first) whose trajectories are collected
    and which its fine-tuned child starts from: the last one kept (evaluated at or above the keep
    threshold); if none was kept, the best evaluated one (the latest among equals), because a PPO
    run's last checkpoint can be far worse than its best (HandOver seed 2 went from eval success
    0.77 to 0.0 in its last third); if none was evaluated, the last. The note says which fallback."""
    kept = [c for c in checkpoints if c.kept]
    if kept:
        return kept[-1], None
    evaluated = [c for c in checkpoints if c.success_rate is not None]
    if evaluated:
        best = max(evaluated, key=lambda c: (c.success_rate, c.step))
        return best, (
            f"no checkpoint passed the keep threshold; fell back to its best evaluated one "
            f"(step {best.step}, success {best.success_rate}; last: step {checkpoints[-1].step}, "
            f"success {checkpoints[-1].success_rate})"
        )
    last = checkpoints[-1]
    return last, f"no checkpoint was evaluated; fell back to its last (step {last.step})"


def _collecting(step: _Step) -> bool:
    policies = repo.policies_of(step.session, step.iteration.id)
    checkpoints = repo.checkpoints_of(step.session, [p.id for p in policies])
    selected = dict(step.config.get("selected_checkpoints", {}))
    jobs = []
    for policy in policies:
        own = [c for c in checkpoints if c.policy_id == policy.id]
        if not own:
            raise IterationFailed(f"policy {policy.id} ({policy.name}) has no checkpoint")
        chosen, fallback = select_checkpoint(own)
        note = None if fallback is None else f"policy {policy.id}: {fallback}"
        selected[str(policy.id)] = {"checkpoint_id": chosen.id, "step": chosen.step, "kept": fallback is None}
        jobs.append(_job(step, COLLECT, chosen.id, message=note))
    if selected != step.config.get("selected_checkpoints"):
        step.iteration.config = {**step.config, "selected_checkpoints": selected}
    return _settled(step, jobs)


def _selected_checkpoint_ids(config: dict[str, Any]) -> list[int]:
    """The checkpoints an iteration's config selected for collection, one per policy."""
    return [int(v["checkpoint_id"]) for v in config.get("selected_checkpoints", {}).values()]


def _rendering(step: _Step) -> bool:
    trajectories = repo.trajectories_of_checkpoints(step.session, _selected_checkpoint_ids(step.config))
    if not trajectories:
        raise IterationFailed("collection produced no trajectories")
    return _settled(step, [_job(step, RENDER, t.id) for t in trajectories])


def candidate_pairs(
    trajectories: Sequence[tuple[int, str, int]],
    tasks: list[str],
    previous: Sequence[tuple[int, str, int]] = (),
) -> dict[str, list[tuple[int, int]]]:
    """Per task, every pair ``(a, b)`` of trajectory ids of that task and different policies from
    ``(trajectory_id, task, policy_id)`` rows, each once.

    ``previous`` (the parent iteration's rows) adds candidates ``(new, previous)``, never two
    previous ones: the RM then also learns how the fine-tuned policies compare with the policies
    they came from, which is where an exploited RM is wrong."""
    candidates: dict[str, list[tuple[int, int]]] = {}
    for task in tasks:
        rows = [(tid, pid) for tid, t, pid in trajectories if t == task]
        old = [(tid, pid) for tid, t, pid in previous if t == task]
        candidates[task] = [(a, b) for i, (a, pa) in enumerate(rows) for b, pb in rows[i + 1 :] if pa != pb]
        candidates[task] += [(a, b) for a, pa in rows for b, pb in old if pa != pb]
    return candidates


def sample_pairs(
    trajectories: list[tuple[int, str, int]],
    tasks: list[str],
    n_pairs: int,
    seed: int,
    previous: Sequence[tuple[int, str, int]] = (),
) -> list[tuple[str, int, int]]:
    """``n_pairs`` of the :func:`candidate_pairs` as ``(task, a, b)``, drawn uniformly, spread
    evenly over the tasks, without repeats."""
    rng = random.Random(seed)
    candidates = candidate_pairs(trajectories, tasks, previous)
    for task in tasks:
        rng.shuffle(candidates[task])
    pairs: list[tuple[str, int, int]] = []
    while len(pairs) < n_pairs and any(candidates.values()):
        for task in tasks:
            if candidates[task] and len(pairs) < n_pairs:
                a, b = candidates[task].pop()
                pairs.append((task, a, b))
    return pairs


def _rows(trajectories: list[Any]) -> list[tuple[int, str, int]]:
    return [(t.id, t.task, t.policy_id) for t in trajectories if t.policy_id is not None]


def train_candidate_rows(
    session: Session, iteration: Iteration
) -> tuple[list[tuple[int, str, int]], list[tuple[int, str, int]]]:
    """The ``(trajectory_id, task, policy_id)`` rows an iteration's train pairs are made of: its
    own collected trajectories, and with ``compare_with_parent`` its parent's (else none)."""
    rows = _rows(repo.trajectories_of_checkpoints(session, _selected_checkpoint_ids(iteration.config)))
    previous: list[tuple[int, str, int]] = []
    if iteration.config.get("compare_with_parent") and iteration.parent_id is not None:
        parent = repo.by_id(session, iteration.parent_id)
        assert parent is not None
        previous = _rows(repo.trajectories_of_checkpoints(session, _selected_checkpoint_ids(parent.config)))
    return rows, previous


def scored_selection(session: Session, iteration: Iteration) -> RewardModel | None:
    """The parent's ready RM when the iteration chooses its pairs by score (``pair_selection``
    ``disagreement`` or ``entropy``); None when it draws them uniformly (also without a parent RM)."""
    if iteration.config.get("pair_selection", "uniform") == "uniform" or iteration.parent_id is None:
        return None
    parent_rm = repo.reward_model_of(session, iteration.parent_id)
    return parent_rm if parent_rm is not None and parent_rm.status == RewardModelStatus.ready else None


def _labeling(step: _Step) -> bool:
    iteration = step.iteration
    batch = repo.train_batch_of(step.session, iteration.id)
    if batch is None and scored_selection(step.session, iteration) is not None:
        # Scoring the candidates needs the RM (torch): a job of its own makes the batch.
        if not _settled(step, [_job(step, SELECT_PAIRS, iteration.id)]):
            return False
        batch = repo.train_batch_of(step.session, iteration.id)
        if batch is None:
            raise IterationFailed("pair selection finished without making the train batch")
    if batch is None:
        rows, previous = train_candidate_rows(step.session, iteration)
        pairs = sample_pairs(
            rows, list(step.config["tasks"]), int(step.config["pairs_per_batch"]), iteration.id, previous
        )
        if not pairs:
            raise IterationFailed("no pair of trajectories of the same task and different policies")
        batch = batches_repo.add_with_pairs(
            step.session,
            BatchPurpose.train,
            int(step.config.get("labels_per_pair", 1)),
            [(task, a, b, None) for task, a, b in pairs],
            None,
            iteration.id,
        )
    labels_in, wanted = repo.label_counts(step.session, batch.id)
    return labels_in >= wanted


def _training_rm(step: _Step) -> bool:
    iteration = step.iteration
    row = repo.reward_model_of(step.session, iteration.id)
    if row is None:
        parent = repo.reward_model_of(step.session, iteration.parent_id) if iteration.parent_id else None
        row = RewardModel(
            iteration_id=iteration.id,
            parent_id=parent.id if parent is not None else None,
            status=RewardModelStatus.created,
            config=dict(step.config.get("rm", {})),
            created_at=utcnow(),
        )
        step.session.add(row)
        step.session.flush()
    return _settled(step, [_job(step, TRAIN_RM, row.id)])


PHASE_STEPS: dict[str, Callable[[_Step], bool]] = {
    "training_policies": _training_policies,
    "collecting": _collecting,
    "rendering": _rendering,
    "labeling": _labeling,
    "training_rm": _training_rm,
}


def _send_all(send: Send, outbox: list[tuple[str, tuple[Any, ...]]]) -> None:
    for name, args in outbox:
        send(name, *args)


def advance_iteration(db: Database, iteration_id: int, send: Send) -> str | None:
    """Move the iteration as far as its rows allow; returns its phase afterwards."""
    with db.session() as session:
        begin_write(session)
        iteration = repo.by_id(session, iteration_id, for_update=True)
        if iteration is None:
            raise ValueError(f"iteration {iteration_id} does not exist")
        if iteration.status not in (IterationStatus.created, IterationStatus.running):
            session.rollback()
            return iteration.phase
        step = _Step(session, iteration)
        try:
            if iteration.status == IterationStatus.created:
                _create_policies(step)
                session.flush()
                iteration.status, iteration.phase = IterationStatus.running, PHASES[0]
            while iteration.phase in PHASE_STEPS and PHASE_STEPS[iteration.phase](step):
                iteration.phase = PHASES[PHASES.index(iteration.phase) + 1]
            if iteration.phase == "done":
                iteration.status = IterationStatus.done
        except IterationFailed as exc:
            step.outbox.clear()
            iteration.status, iteration.error = IterationStatus.failed, str(exc)
        iteration.updated_at = utcnow()
        phase = iteration.phase
        session.commit()
    _send_all(send, step.outbox)
    return phase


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
    outbox: list[tuple[str, tuple[Any, ...]]] = []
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
                outbox.append((job.kind, task_args(job, config)))
                reaped.append(Reaped(job.id, True, job.message))
            else:
                job.status = JobStatus.failed
                job.error = (
                    f"worker lost: heartbeat stopped (last {beat}) on attempt {job.attempts} of {limit}"
                )
                job.finished_at = utcnow()
                reaped.append(Reaped(job.id, False, job.error))
        session.commit()
    _send_all(send, outbox)
    return reaped


def tick(
    db: Database, send: Send, *, stale_seconds: float = STALE_SECONDS, queued_seconds: float = QUEUED_SECONDS
) -> dict[int, str | None]:
    """Reap stale jobs, then advance every unfinished iteration (the periodic poll)."""
    reap_stale_jobs(db, send, stale_seconds=stale_seconds, queued_seconds=queued_seconds)
    with db.session() as session:
        ids = repo.running_ids(session)
    return {iteration_id: advance_iteration(db, iteration_id, send) for iteration_id in ids}
