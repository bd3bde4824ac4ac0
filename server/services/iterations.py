"""Iterations over REST: launch, read progress, cancel, cut labeling short.

The phases themselves are moved by the orchestrator in the workers (``worker/orchestrator.py``);
this side writes the row that asks for an iteration and reads the rows that tell how far it got.
"""

from __future__ import annotations

from datetime import timedelta
from typing import Literal, cast

from sqlalchemy.orm import Session

from server.config import Settings
from server.db.base import utcnow
from server.db.models import (
    FINETUNED_KINDS,
    RM_VARIANTS,
    BatchPurpose,
    Iteration,
    IterationStatus,
    Job,
    JobStatus,
    Policy,
    PolicyKind,
    RewardModelStatus,
    VideoStatus,
)
from server.db.session import begin_write
from server.jobs import enqueue_after_commit
from server.repositories import batches as batches_repo
from server.repositories import iterations as repo
from server.repositories import jobs as jobs_repo
from server.schemas.iterations import (
    PHASES,
    TYPED,
    EvaluateAccepted,
    EvaluateRequest,
    IterationCreate,
    IterationDetail,
    IterationPublic,
    JobPublic,
    Phase,
    PhaseProgress,
)
from server.schemas.training_configs import setting_bound_problem
from server.services.errors import Conflict, Invalid, NotFound

ADVANCE_TASK = "iteration.advance"
EVALUATE_TASK = "iteration.evaluate"
"""The worker's analysis of an evaluated iteration (``worker/tasks/evaluation.py``)."""
EVALUABLE_PHASES = ("labeling", "training_rm", "done")
"""Phases in which every trajectory of the iteration is collected and rendered."""
PHASE_JOB_KIND = {
    "training_policies": "ppo.train_policy",
    "collecting": "sim.collect_trajectories",
    "rendering": "sim.render_trajectory",
    "training_rm": "rm.train",
}


def check_setting_bounds(body: IterationCreate, settings: Settings) -> None:
    """Raise Invalid naming the first training-config field above its ``DEXPREFS_MAX_*`` bound."""
    for name, model in TYPED.items():
        problem = setting_bound_problem(name, model, getattr(body, name), settings)
        if problem is not None:
            raise Invalid(problem)


def create_iteration(session: Session, settings: Settings, body: IterationCreate) -> Iteration:
    """Check the configs' bounds in ``settings``, store the iteration (status ``created``) and ask
    the orchestrator to start it."""
    check_setting_bounds(body, settings)
    begin_write(session)
    parent = None
    if body.parent_id is not None:
        parent = repo.by_id(session, body.parent_id)
        if parent is None:
            raise Invalid(f"parent_id: iteration {body.parent_id} does not exist")
    elif not body.from_scratch:
        parent = repo.latest_done(session)
    if parent is not None:
        if parent.status != IterationStatus.done:
            raise Invalid(f"parent_id: iteration {parent.id} is {parent.status}, not done")
        missing = sorted(set(body.tasks) - set(parent.config.get("tasks", [])))
        if missing:
            raise Invalid(
                f"tasks: iteration {parent.id} has no policies of {', '.join(missing)} to fine-tune "
                "(send from_scratch: true to train new ones)"
            )
        parent_members = int((parent.config.get("rm") or {}).get("ensemble_size", 1))
        if body.train_rm and body.pair_selection == "disagreement" and parent_members < 2:
            raise Invalid(
                f"pair_selection: disagreement needs the parent's RM to be an ensemble, and iteration "
                f"{parent.id} trains {parent_members} RM (rm.ensemble_size); use entropy, or a parent "
                "with rm.ensemble_size >= 2"
            )
    _check_finetuning_reward_model(session, body, parent)
    config = body.model_dump(exclude={"parent_id", "from_scratch"})
    iteration = Iteration(
        index=parent.index + 1 if parent is not None else repo.next_index(session),
        parent_id=parent.id if parent is not None else None,
        status=IterationStatus.created,
        config=config,
        created_at=utcnow(),
        updated_at=utcnow(),
    )
    session.add(iteration)
    session.flush()
    enqueue_after_commit(session, settings, ADVANCE_TASK, iteration.id)
    session.commit()
    return iteration


def _check_finetuning_reward_model(session: Session, body: IterationCreate, parent: Iteration | None) -> None:
    """Refuse, naming the field, an arm without a parent, a named RM that is missing or not ready,
    and an RM objective whose parent trained no RM when none is named."""
    if parent is None:
        if not body.train_rm:
            raise Invalid(
                "train_rm: false needs a parent iteration to fine-tune; an iteration that trains "
                "originals makes the first train batch"
            )
        if body.reward_model_id is not None:
            raise Invalid(
                "reward_model_id: an iteration without a parent trains originals and fine-tunes nothing"
            )
        return
    if body.reward_model_id is not None:
        named = repo.reward_model_by_id(session, body.reward_model_id)
        if named is None:
            raise Invalid(f"reward_model_id: reward model {body.reward_model_id} does not exist")
        if named.status != RewardModelStatus.ready:
            raise Invalid(f"reward_model_id: reward model {named.id} is {named.status}, not ready")
        return
    variant = str(body.finetune.get("variant", "rm"))
    if variant in RM_VARIANTS and not parent.config.get("train_rm", True):
        raise Invalid(
            f"reward_model_id: iteration {parent.id} trained no reward model (train_rm false), and "
            f"finetune.variant {variant} needs one: name the RM that fine-tunes this iteration"
        )


def _get(session: Session, iteration_id: int, *, for_update: bool = False) -> Iteration:
    iteration = repo.by_id(session, iteration_id, for_update=for_update)
    if iteration is None:
        raise NotFound(f"iteration {iteration_id} does not exist")
    return iteration


def progress(session: Session, iteration: Iteration, jobs: list[Job]) -> list[PhaseProgress]:
    """Current / total of every phase, from the rows (the CLI and the dashboard show the same)."""
    config = iteration.config
    n_policies = len(repo.policies_of(session, iteration.id)) or len(config.get("tasks", [])) * int(
        config.get("seeds_per_task", 0)
    )
    succeeded: dict[str, int] = {}
    for job in jobs:
        if job.status == JobStatus.succeeded:
            succeeded[job.kind] = succeeded.get(job.kind, 0) + 1
    batch = repo.train_batch_of(session, iteration.id)
    if batch is not None:
        labels_in, labels_wanted = repo.label_counts(session, batch.id)
    else:
        labels_in = 0
        labels_wanted = int(config.get("pairs_per_batch", 0)) * int(config.get("labels_per_pair", 1))
    trains_rm = bool(config.get("train_rm", True))
    if not trains_rm:
        labels_wanted = 0
    totals = {
        "training_policies": n_policies,
        "collecting": n_policies,
        "rendering": n_policies * int(config.get("rollouts_per_checkpoint", 5)),
        "labeling": labels_wanted,
        "training_rm": 1 if trains_rm else 0,
        "done": 0,
    }
    render_jobs = sum(1 for job in jobs if job.kind == PHASE_JOB_KIND["rendering"])
    if render_jobs:
        totals["rendering"] = render_jobs  # a rollout may end early; count what was collected
    current_index = PHASES.index(iteration.phase) if iteration.phase in PHASES else -1
    out = []
    for index, phase in enumerate(PHASES[:-1]):
        current = labels_in if phase == "labeling" else succeeded.get(PHASE_JOB_KIND[phase], 0)
        state: Literal["pending", "active", "done"]
        if iteration.status == IterationStatus.done or index < current_index:
            state = "done"
        elif index == current_index:
            state = "active"
        else:
            state = "pending"
        out.append(
            PhaseProgress(
                phase=cast(Phase, phase),
                current=min(current, totals[phase]),
                total=totals[phase],
                state=state,
            )
        )
    return out


def to_public(session: Session, iteration: Iteration, jobs: list[Job] | None = None) -> IterationPublic:
    jobs = repo.jobs_of(session, iteration.id) if jobs is None else jobs
    return IterationPublic(
        id=iteration.id,
        index=iteration.index,
        parent_id=iteration.parent_id,
        status=iteration.status,
        phase=cast(Phase | None, iteration.phase),  # the orchestrator writes only PHASES
        error=iteration.error,
        config=iteration.config,
        progress=progress(session, iteration, jobs),
        created_at=iteration.created_at,
        updated_at=iteration.updated_at,
    )


def detail(session: Session, iteration_id: int) -> IterationDetail:
    iteration = _get(session, iteration_id)
    jobs = repo.jobs_of(session, iteration.id)
    batch = repo.train_batch_of(session, iteration.id)
    reward_model = repo.reward_model_of(session, iteration.id)
    return IterationDetail(
        **to_public(session, iteration, jobs).model_dump(),
        jobs=[
            JobPublic(
                id=job.id,
                kind=job.kind,
                target_id=job.target_id,
                status=job.status.value,
                current=job.current,
                total=job.total,
                message=job.message,
                error=job.error,
                attempts=job.attempts,
                heartbeat_at=job.heartbeat_at,
                started_at=job.started_at,
                finished_at=job.finished_at,
            )
            for job in jobs
        ],
        batch_id=batch.id if batch is not None else None,
        reward_model_id=reward_model.id if reward_model is not None else None,
    )


def listed(session: Session) -> list[IterationPublic]:
    return [to_public(session, iteration) for iteration in repo.listed(session)]


def cancel(session: Session, iteration_id: int) -> Iteration:
    """Stop the iteration: its queued and running jobs are marked cancelled (a task already running
    finishes its work, and the orchestrator ignores the result)."""
    begin_write(session)
    iteration = _get(session, iteration_id, for_update=True)
    if iteration.status in (IterationStatus.done, IterationStatus.failed, IterationStatus.cancelled):
        raise Conflict(f"iteration {iteration_id} is already {iteration.status}")
    iteration.status = IterationStatus.cancelled
    iteration.updated_at = utcnow()
    jobs_repo.cancel_open_of_iteration(session, iteration_id, error="iteration cancelled", now=utcnow())
    session.commit()
    return iteration


def advance(session: Session, settings: Settings, iteration_id: int) -> Iteration:
    """End labeling now: train the RM on the labels that are in."""
    begin_write(session)
    iteration = _get(session, iteration_id, for_update=True)
    if iteration.status != IterationStatus.running or iteration.phase != "labeling":
        raise Conflict(
            f"iteration {iteration_id} is {iteration.status} in phase {iteration.phase}; "
            "only labeling can be advanced by hand, the other phases advance when their jobs finish"
        )
    batch = repo.train_batch_of(session, iteration.id)
    if batch is None or repo.label_counts(session, batch.id)[0] == 0:
        raise Conflict(f"iteration {iteration_id} has no labels yet: nothing to train the reward model on")
    iteration.phase = "training_rm"
    iteration.updated_at = utcnow()
    enqueue_after_commit(session, settings, ADVANCE_TASK, iteration.id)
    session.commit()
    return iteration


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
    iteration = _get(session, iteration_id, for_update=True)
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
