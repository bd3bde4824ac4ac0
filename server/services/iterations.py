"""Iterations over REST: launch, read progress, cancel, cut labeling short.

The phases themselves are moved by the orchestrator in the workers (``worker/orchestrator.py``);
this side writes the row that asks for an iteration and reads the rows that tell how far it got.
"""

from __future__ import annotations

import json
from typing import Literal, cast

from sqlalchemy.orm import Session

from server.artifacts import ArtifactStore, UnsafePathError, missing_checkpoint_files
from server.config import Settings
from server.db.base import utcnow
from server.db.models import (
    RM_VARIANTS,
    BatchPurpose,
    Iteration,
    IterationStatus,
    Job,
    JobStatus,
    RewardModelStatus,
)
from server.db.session import begin_write
from server.jobs import enqueue_after_commit
from server.repositories import iterations as repo
from server.repositories import jobs as jobs_repo
from server.schemas.iterations import (
    PHASES,
    TYPED,
    IterationCreate,
    IterationDetail,
    IterationPublic,
    JobPublic,
    Phase,
    PhaseProgress,
)
from server.schemas.training_configs import (
    finetune_ppo_config,
    ppo_consistency_problem,
    setting_bound_problem,
)
from server.services.errors import Conflict, Invalid, NotFound

ADVANCE_TASK = "iteration.advance"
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
    _check_warmup(body, parent)
    _check_ppo_consistency(body, parent)
    _check_finetuning_reward_model(session, body, parent)
    _check_originals_from(settings, body, parent)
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


def _check_ppo_consistency(body: IterationCreate, parent: Iteration | None) -> None:
    """Refuse, naming the field, PPO settings that the worker would refuse for some task once the
    iteration's jobs run: the originals' ``ppo`` when the iteration trains originals, and the
    fine-tunes' ``ppo`` under ``finetune_ppo`` always (an iteration that trains originals carries
    it to the iterations that continue it)."""
    finetunes = finetune_ppo_config(body.ppo, body.finetune_ppo)
    for task in body.tasks:
        problem = None
        if parent is None:
            problem = ppo_consistency_problem("ppo", task, body.ppo, task in body.originals_from)
        if problem is None:
            problem = ppo_consistency_problem("finetune_ppo", task, finetunes, has_start=True)
        if problem is not None:
            raise Invalid(problem)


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


def _check_warmup(body: IterationCreate, parent: Iteration | None) -> None:
    """Refuse, naming the field, a scored ``pair_selection`` that an iteration without a parent RM
    cannot run: its uniform share is the warm-up batch whose labels train the RM that chooses the
    rest, so the share must hold at least one pair, and ``disagreement`` needs that RM to be an
    ensemble."""
    if not body.train_rm or body.pair_selection == "uniform":
        return
    if parent is not None and parent.config.get("train_rm", True):
        return  # the parent's RM scores the candidates
    warmup = round(body.uniform_share * body.pairs_per_batch)
    if warmup < 1:
        raise Invalid(
            f"uniform_share: {body.uniform_share} of {body.pairs_per_batch} pairs is no pair; with no "
            f"parent RM to score candidates, the uniform share is the warm-up batch whose labels train "
            f"the RM that chooses the rest"
        )
    members = int(body.rm.get("ensemble_size", 1))
    if body.pair_selection == "disagreement" and members < 2 and warmup < body.pairs_per_batch:
        raise Invalid(
            f"rm.ensemble_size: disagreement after the warm-up batch needs its RM to be an ensemble "
            f"(rm.ensemble_size >= 2, got {members}); use entropy, or a larger ensemble"
        )


def train_label_progress(session: Session, iteration: Iteration) -> tuple[int, int]:
    """``(labels in, labels wanted)`` of the iteration's train batches. Before they exist, and while
    a warm-up batch waits for the batch its RM will choose, what is wanted is the plan,
    ``pairs_per_batch * labels_per_pair``; an iteration that trains no RM wants none."""
    config = iteration.config
    if not config.get("train_rm", True):
        return 0, 0
    planned = int(config.get("pairs_per_batch", 0)) * int(config.get("labels_per_pair", 1))
    counts = repo.train_label_counts(session, iteration.id)
    if counts is None:
        return 0, planned
    batches = repo.batches_of(session, iteration.id, BatchPurpose.train)
    scored = config.get("pair_selection", "uniform") != "uniform"
    if scored and all(batch.pair_selection == "uniform" for batch in batches):
        return counts[0], max(counts[1], planned)  # a warm-up batch: the chosen one is still to come
    return counts


def _check_originals_from(settings: Settings, body: IterationCreate, parent: Iteration | None) -> None:
    """Refuse, naming the field, pretrained originals for an iteration that fine-tunes, and a path
    that is not a checkpoint folder of the task inside the artifact store."""
    if not body.originals_from:
        return
    if parent is not None:
        raise Invalid(
            f"originals_from: this iteration fine-tunes iteration {parent.id}'s policies; pretrained "
            "originals start an iteration that trains originals (send from_scratch: true)"
        )
    store = ArtifactStore(settings.artifacts_dir)
    for task, relative in body.originals_from.items():
        field = f"originals_from.{task}"
        try:
            folder = store.path(relative)
        except UnsafePathError as exc:
            raise Invalid(f"{field}: {exc}") from None
        try:
            missing = missing_checkpoint_files(folder)
        except OSError as exc:  # e.g. a name longer than the file system allows
            raise Invalid(
                f"{field}: {relative[:80]!r} cannot be read in the artifact store: {exc.strerror}"
            ) from None
        if missing:
            raise Invalid(
                f"{field}: {relative!r} is not a policy checkpoint folder in the artifact store "
                f"(no {', '.join(missing)})"
            )
        try:
            saved_task = json.loads((folder / "config.json").read_text()).get("task")
        except (OSError, ValueError, AttributeError):
            raise Invalid(f"{field}: {relative!r}/config.json is not a PPO config") from None
        if saved_task != task:
            raise Invalid(f"{field}: {relative!r} is a policy of {saved_task!r}, not {task!r}")


def get_iteration(session: Session, iteration_id: int, *, for_update: bool = False) -> Iteration:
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
    labels_in, labels_wanted = train_label_progress(session, iteration)
    trains_rm = bool(config.get("train_rm", True))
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
    iteration = get_iteration(session, iteration_id)
    jobs = repo.jobs_of(session, iteration.id)
    train_batches = repo.batches_of(session, iteration.id, BatchPurpose.train)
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
        batch_id=train_batches[0].id if train_batches else None,
        train_batch_ids=[batch.id for batch in train_batches],
        reward_model_id=reward_model.id if reward_model is not None else None,
    )


def listed(session: Session) -> list[IterationPublic]:
    return [to_public(session, iteration) for iteration in repo.listed(session)]


def cancel(session: Session, iteration_id: int) -> Iteration:
    """Stop the iteration: its queued and running jobs are marked cancelled (a task already running
    finishes its work, and the orchestrator ignores the result)."""
    begin_write(session)
    iteration = get_iteration(session, iteration_id, for_update=True)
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
    iteration = get_iteration(session, iteration_id, for_update=True)
    if iteration.status != IterationStatus.running or iteration.phase != "labeling":
        raise Conflict(
            f"iteration {iteration_id} is {iteration.status} in phase {iteration.phase}; "
            "only labeling can be advanced by hand, the other phases advance when their jobs finish"
        )
    counts = repo.train_label_counts(session, iteration.id)
    if counts is None or counts[0] == 0:
        raise Conflict(f"iteration {iteration_id} has no labels yet: nothing to train the reward model on")
    iteration.phase = "training_rm"
    iteration.updated_at = utcnow()
    enqueue_after_commit(session, settings, ADVANCE_TASK, iteration.id)
    session.commit()
    return iteration
