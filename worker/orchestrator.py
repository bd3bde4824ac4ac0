"""The iteration state machine (docs/iterations.md): rows in, jobs out, no memory between calls.

``advance_iteration`` reads an iteration's rows, settles the jobs of its current phase (a failed
job is sent again until ``max_attempts``, then the iteration fails with the job's reason), creates
the jobs of the phase when none exist yet, and moves to the next phase when all of them
succeeded. It holds the iteration's row lock (SQLite: the write lock) while it decides, and sends
the Celery messages only after that transaction committed, so running it twice, or concurrently,
creates nothing twice.

Phases: ``training_policies`` (Alg. 1: one policy after the other within a task, tasks side by
side) -> ``collecting`` (the last kept checkpoint of each policy, else its best evaluated one,
else its last, recorded) -> ``rendering`` -> ``labeling`` (a train batch of cross-policy pairs of the same task,
drawn uniformly or chosen by the parent's RM; with a scored ``pair_selection`` and no parent RM, a
uniform warm-up batch first, then the batch its RM chooses) -> ``training_rm`` -> ``done``. An iteration with ``train_rm`` false (a baseline arm) passes
through ``labeling`` and ``training_rm`` with nothing to do.

The phases' helpers live by job: job kinds, arguments, creation and retries in
``worker.iteration_jobs``; the policies an iteration trains in ``worker.iteration_policies``; the
checkpoint choice in ``worker.checkpoint_selection``; the train pairs' candidates and uniform draw
in ``worker.pair_candidates``; the reaper of stale jobs in ``worker.job_reaper``. Their public
names are importable from here too. ``tick`` is the periodic poll: the reaper, then every
unfinished iteration.
"""

from __future__ import annotations

from collections.abc import Callable

from server.db.base import utcnow
from server.db.models import BatchPurpose, IterationStatus, Policy, RewardModel, RewardModelStatus
from server.db.session import Database, begin_write
from server.repositories import batches as batches_repo
from server.repositories import iterations as repo
from worker.checkpoint_selection import select_checkpoint, selected_checkpoint_ids
from worker.iteration_jobs import (
    COLLECT,
    DEFAULT_MAX_ATTEMPTS,
    PHASE_JOB_KIND,
    RENDER,
    RESENDABLE,
    SELECT_PAIRS,
    TRAIN_POLICY,
    TRAIN_RM,
    IterationFailed,
    Send,
    Step,
    job_message,
    phase_job,
    send_all,
    settled,
    task_args,
)
from worker.iteration_policies import create_policies, finetune_ppo_config
from worker.job_reaper import QUEUED_SECONDS, STALE_SECONDS, STOPPED, Reaped, reap_stale_jobs
from worker.pair_candidates import (
    candidate_pairs,
    labelled_tasks,
    sample_pairs,
    scored_selection,
    train_candidate_rows,
    warmup_pairs,
)

__all__ = [
    "COLLECT",
    "DEFAULT_MAX_ATTEMPTS",
    "PHASES",
    "PHASE_JOB_KIND",
    "PHASE_STEPS",
    "QUEUED_SECONDS",
    "RENDER",
    "RESENDABLE",
    "SELECT_PAIRS",
    "STALE_SECONDS",
    "STOPPED",
    "TRAIN_POLICY",
    "TRAIN_RM",
    "IterationFailed",
    "Reaped",
    "Send",
    "advance_iteration",
    "candidate_pairs",
    "finetune_ppo_config",
    "job_message",
    "reap_stale_jobs",
    "sample_pairs",
    "scored_selection",
    "select_checkpoint",
    "task_args",
    "tick",
    "train_candidate_rows",
]

PHASES = ("training_policies", "collecting", "rendering", "labeling", "training_rm", "done")


def _training_policies(step: Step) -> bool:
    policies = repo.policies_of(step.session, step.iteration.id)
    by_set: dict[tuple[str, str], list[Policy]] = {}
    for policy in policies:
        by_set.setdefault((policy.task, policy.kind.value), []).append(policy)
    done = True
    for members in by_set.values():
        # Alg. 1: a policy is trained against the finished ones of its set, so one at a time.
        for policy in members:
            job = phase_job(step, TRAIN_POLICY, policy.id)
            if not settled(step, [job]):
                done = False
                break
    return done


def _collecting(step: Step) -> bool:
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
        jobs.append(phase_job(step, COLLECT, chosen.id, message=note))
    if selected != step.config.get("selected_checkpoints"):
        step.iteration.config = {**step.config, "selected_checkpoints": selected}
    return settled(step, jobs)


def _rendering(step: Step) -> bool:
    trajectories = repo.trajectories_of_checkpoints(step.session, selected_checkpoint_ids(step.config))
    if not trajectories:
        raise IterationFailed("collection produced no trajectories")
    return settled(step, [phase_job(step, RENDER, t.id) for t in trajectories])


def _labeling(step: Step) -> bool:
    iteration = step.iteration
    if not step.config.get("train_rm", True):
        return True  # a baseline arm: no train batch
    warmup = warmup_pairs(step.session, iteration)
    batches = repo.batches_of(step.session, iteration.id, BatchPurpose.train)
    if not batches and warmup is None and scored_selection(step.session, iteration) is not None:
        # Scoring the candidates needs the RM (torch): a job of its own makes the batch.
        if not _select_pairs(step, expected=1):
            return False
    elif not batches:
        rows, previous = train_candidate_rows(step.session, iteration)
        pairs = sample_pairs(
            rows,
            labelled_tasks(step.config),
            warmup if warmup is not None else int(step.config["pairs_per_batch"]),
            iteration.id,
            previous,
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
        batches = [batch]
    if warmup is not None and len(batches) == 1:
        labels_in, wanted = repo.label_counts(step.session, batches[0].id)
        if labels_in < wanted:
            return False
        # The warm-up's labels train an RM that scores the other candidates (torch: a job).
        if not _select_pairs(step, expected=2):
            return False
    counts = repo.train_label_counts(step.session, iteration.id)
    assert counts is not None
    return counts[0] >= counts[1]


def _select_pairs(step: Step, expected: int) -> bool:
    """Whether the iteration's ``rm.select_pairs`` job has made its batch, the ``expected``-th
    train batch of the iteration; sends the job when it has not been sent."""
    if not settled(step, [phase_job(step, SELECT_PAIRS, step.iteration.id)]):
        return False
    if len(repo.batches_of(step.session, step.iteration.id, BatchPurpose.train)) < expected:
        raise IterationFailed("pair selection finished without making the train batch")
    return True


def _training_rm(step: Step) -> bool:
    iteration = step.iteration
    if not step.config.get("train_rm", True):
        return True  # a baseline arm: fine-tuned with a named RM or the parent's, none of its own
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
    return settled(step, [phase_job(step, TRAIN_RM, row.id)])


PHASE_STEPS: dict[str, Callable[[Step], bool]] = {
    "training_policies": _training_policies,
    "collecting": _collecting,
    "rendering": _rendering,
    "labeling": _labeling,
    "training_rm": _training_rm,
}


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
        step = Step(session, iteration)
        try:
            if iteration.status == IterationStatus.created:
                create_policies(step)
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
    send_all(send, step.outbox)
    return phase


def tick(
    db: Database, send: Send, *, stale_seconds: float = STALE_SECONDS, queued_seconds: float = QUEUED_SECONDS
) -> dict[int, str | None]:
    """Reap stale jobs, then advance every unfinished iteration (the periodic poll)."""
    reap_stale_jobs(db, send, stale_seconds=stale_seconds, queued_seconds=queued_seconds)
    with db.session() as session:
        ids = repo.running_ids(session)
    return {iteration_id: advance_iteration(db, iteration_id, send) for iteration_id in ids}
