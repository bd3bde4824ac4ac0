"""Request and response models of the iteration API (docs/iterations.md).

The API process never imports the worker, so the names of the worker's config fields are listed
here; ``tests/server/test_iterations.py`` checks them against the worker's dataclasses.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    ValidationInfo,
    field_validator,
    model_validator,
)

from server.schemas.ids import RowId
from server.schemas.training_configs import (
    PRESET_NAMES,
    FinetuneOverrides,
    PPOOverrides,
    RMOverrides,
    checked_overrides,
)

TASK_NAMES = (
    "ShadowHand", "HandOver", "CatchUnderarm", "CatchOver2Underarm", "CatchAbreast",
    "TwoCatchUnderarm", "CatchUnderarmPen", "CatchAbreastPen", "TwoCatchAbreast", "PushBlock", "BlockStack",
    "GraspAndPlace", "GraspAndPlaceEgg", "LiftUnderarm", "Switch", "DoorOpenOutward",
    "DoorOpenInward", "DoorCloseInward", "Pen", "Scissors", "BottleCap", "DoorCloseOutward", "SwingCup",
    "Kettle", "ReOrientation",
)  # fmt: skip
"""The tasks an iteration can train: ``sim.list_tasks()``, listed here because the API process
never imports sim (``tests/server/test_iterations.py`` checks that the two agree)."""

PPO_BUDGET_KEYS = frozenset({"preset", "env_steps"})
"""Keys of a ``ppo`` / ``finetune_ppo`` config that are not PPOConfig fields: the named preset the
fields start from (``worker.training.ppo.config.PRESETS``) and a budget in env steps, which the
worker turns into ``total_iterations``."""

PPO_FIELDS = frozenset(PPOOverrides.model_fields) - PPO_BUDGET_KEYS
"""PPOConfig fields an iteration may override (``task`` and ``seed`` are set per policy)."""

PPO_PRESETS = PRESET_NAMES
"""The preset names; ``tests/server/test_iterations.py`` checks them against the worker's."""

RM_FIELDS = frozenset(RMOverrides.model_fields)
"""RMTrainConfig fields, plus ``ensemble_size``."""

FINETUNE_FIELDS = frozenset(FinetuneOverrides.model_fields)
"""FinetuneRewardConfig fields."""

TYPED: dict[str, type[PPOOverrides] | type[FinetuneOverrides] | type[RMOverrides]] = {
    "ppo": PPOOverrides,
    "finetune_ppo": PPOOverrides,
    "finetune": FinetuneOverrides,
    "rm": RMOverrides,
}
ALLOWED = {
    "ppo": PPO_FIELDS | PPO_BUDGET_KEYS,
    "finetune_ppo": PPO_FIELDS | PPO_BUDGET_KEYS,
    "finetune": FINETUNE_FIELDS,
    "rm": RM_FIELDS,
}

PHASES = ("training_policies", "collecting", "rendering", "labeling", "training_rm", "done")
Phase = Literal["training_policies", "collecting", "rendering", "labeling", "training_rm", "done"]
Status = Literal["created", "running", "done", "failed", "cancelled"]


def _check_keys(name: str, values: dict[str, Any], allowed: frozenset[str]) -> dict[str, Any]:
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise ValueError(
            f"{name}: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}"
        )
    return values


class IterationCreate(BaseModel):
    """One iteration of the loop. A later iteration (``parent_id``, or by default the latest done
    iteration) fine-tunes its parent's policies with the parent's reward model."""

    model_config = ConfigDict(extra="forbid")

    tasks: list[str] = Field(
        min_length=1,
        max_length=64,
        # The validator below gives the message; the document lists the names.
        json_schema_extra={"items": {"type": "string", "enum": list(TASK_NAMES)}, "uniqueItems": True},
    )
    """Task names (``sim.list_tasks()``), each at most once."""
    unseen_tasks: list[str] = Field(default_factory=list, max_length=64)
    """Tasks of ``tasks`` kept out of every train batch: their policies are trained, fine-tuned,
    rolled out and evaluated like the others, but the RM never learns from their trajectories,
    so the report counts them as unseen (the paper's unseen tasks)."""
    seeds_per_task: int = Field(default=2, ge=2, le=64)
    """Policies per task; at least 2, because a pair shows trajectories of different policies."""
    ppo: dict[str, Any] = Field(default_factory=dict)
    """PPOConfig overrides for every policy (budgets, checkpoint interval and keep threshold)."""
    finetune_ppo: dict[str, Any] = Field(default_factory=dict)
    """Further PPOConfig overrides for fine-tuning (a later iteration), e.g. its own budget."""
    finetune: dict[str, Any] = Field(default_factory=dict)
    """FinetuneRewardConfig of a later iteration (variant, alpha, ...)."""
    rollouts_per_checkpoint: int = Field(default=5, ge=1, le=100)
    collect_deterministic: StrictBool = True
    """Roll out the policy's mean action (True) or sample from it, as in training (False)."""
    pairs_per_batch: int = Field(default=100, ge=1, le=100_000)
    """Pairs in the iteration's train batch, spread over the tasks."""
    compare_with_parent: StrictBool = False
    """A later iteration's train pairs may also pair a new trajectory with one of the parent
    iteration's (other policy, same task), so the RM learns how fine-tuning changed the motion."""
    labels_per_pair: int = Field(default=1, ge=1, le=50)
    pair_selection: Literal["uniform", "disagreement", "entropy"] = "uniform"
    """How the train batch's pairs are chosen among the candidates: ``uniform``, or with the
    parent's RM the pairs its ensemble members disagree on most (``disagreement``, which needs the
    parent's ``rm.ensemble_size`` >= 2) or whose predicted preference is closest to 0.5
    (``entropy``). An iteration without a parent RM (iteration 1) first labels its uniform share
    as a warm-up batch; an RM trained on those labels with the ``rm`` config (an ensemble for
    ``disagreement``) then chooses the rest of the pairs the same way."""
    uniform_share: float = Field(default=0.25, ge=0, le=1)
    """With ``disagreement`` or ``entropy``: the share of each task's pairs still drawn uniformly,
    so that the RM keeps seeing the whole space; without a parent RM, the warm-up batch's share
    of ``pairs_per_batch`` (at least one pair)."""
    rm: dict[str, Any] = Field(default_factory=dict)
    """RMTrainConfig of the iteration's reward model (plus ``ensemble_size``)."""
    parent_id: RowId | None = None
    """The iteration to continue; when left out, the latest done iteration that trained a reward
    model (``train_rm``)."""
    reward_model_id: RowId | None = None
    """The ready RM whose reward fine-tunes this iteration's policies, instead of the parent
    iteration's; it also judges their trajectories when the iteration trains none of its own."""
    train_rm: StrictBool = True
    """False: the iteration fine-tunes, collects and renders, then is done, with no train batch and
    no RM of its own; it is evaluated like any other. A baseline arm that spends no train labels
    (task-only fine-tuning, the RM-only ablation or reward engineering beside the main chain, with
    the main chain's RM as ``reward_model_id``)."""
    originals_from: dict[str, str] = Field(default_factory=dict, max_length=64)
    """Per task, a policy checkpoint folder in the artifact store (a path relative to it, e.g.
    ``pretrained/HandOver``: a ``checkpoints/iter_*`` folder of a ``dexprefs train`` run, copied in)
    whose weights and observation statistics the task's originals start from instead of random
    ones; each seed then trains the ``ppo`` budget from there. Only for an iteration that trains
    originals."""
    from_scratch: StrictBool = False
    """Train new policies from scratch even when a done iteration exists."""
    max_attempts: int = Field(default=3, ge=1, le=20)
    """Tries per job (a failure or a stopped heartbeat) before the iteration fails."""

    @field_validator("tasks")
    @classmethod
    def _distinct_tasks(cls, tasks: list[str]) -> list[str]:
        unknown = [task for task in tasks if task not in TASK_NAMES]
        if unknown:
            shown = ", ".join(repr(task[:64]) for task in unknown[:5])
            raise ValueError(f"tasks: unknown task(s) {shown}; known: {', '.join(TASK_NAMES)}")
        if len(set(tasks)) != len(tasks):
            raise ValueError("tasks: each task at most once")
        return tasks

    @field_validator("ppo", "finetune_ppo", "finetune", "rm")
    @classmethod
    def _known_fields(cls, values: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        return _check_keys(info.field_name or "", values, ALLOWED[info.field_name or ""])

    @field_validator("ppo", "finetune_ppo")
    @classmethod
    def _one_budget(cls, values: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        if "env_steps" in values and "total_iterations" in values:
            raise ValueError(f"{info.field_name}: give env_steps or total_iterations, not both")
        return values

    @field_validator("ppo", "finetune_ppo", "finetune", "rm")
    @classmethod
    def _typed(cls, values: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        name = info.field_name or ""
        return checked_overrides(name, TYPED[name], values)

    @model_validator(mode="after")
    def _unseen_among_the_tasks(self) -> IterationCreate:
        for task in self.unseen_tasks:
            if task not in self.tasks:
                raise ValueError(f"unseen_tasks: {task[:64]!r} is not one of this iteration's tasks")
        if len(set(self.unseen_tasks)) != len(self.unseen_tasks):
            raise ValueError("unseen_tasks: each task at most once")
        if self.train_rm and set(self.tasks) <= set(self.unseen_tasks):
            raise ValueError(
                "unseen_tasks: every task is unseen, so the train batch would have no pairs "
                "(keep at least one task labelled, or send train_rm: false)"
            )
        return self

    @model_validator(mode="after")
    def _one_parent(self) -> IterationCreate:
        if self.from_scratch and self.parent_id is not None:
            raise ValueError("from_scratch and parent_id exclude each other")
        return self

    @model_validator(mode="after")
    def _originals_of_the_tasks(self) -> IterationCreate:
        for task, path in self.originals_from.items():
            if task not in self.tasks:
                raise ValueError(f"originals_from: {task[:64]!r} is not one of this iteration's tasks")
            if not 0 < len(path) <= 500:
                raise ValueError(f"originals_from.{task}: a path of 1-500 characters in the artifact store")
        return self


class IterationCreated(BaseModel):
    id: int


class PhaseProgress(BaseModel):
    phase: Phase
    current: int
    total: int
    state: Literal["pending", "active", "done"]


class JobPublic(BaseModel):
    id: int
    kind: str
    target_id: int | None
    status: str
    current: int
    total: int | None
    message: str | None
    error: str | None
    attempts: int
    heartbeat_at: datetime | None
    started_at: datetime | None
    finished_at: datetime | None


class IterationPublic(BaseModel):
    id: int
    index: int
    parent_id: int | None
    status: Status | str
    phase: Phase | None
    error: str | None
    config: dict[str, Any]
    progress: list[PhaseProgress]
    created_at: datetime
    updated_at: datetime


class IterationDetail(IterationPublic):
    jobs: list[JobPublic]
    batch_id: int | None
    """The iteration's first train batch (null before it exists, and for an arm)."""
    train_batch_ids: list[int] = Field(default_factory=list)
    """Every train batch of the iteration, oldest first: one, or with a scored ``pair_selection``
    and no parent RM the uniform warm-up batch and then the batch its RM chose."""
    reward_model_id: int | None


class IterationsPublic(BaseModel):
    data: list[IterationPublic]
    count: int


EVALUATE_FIELDS = ("labels_per_pair", "pairs_per_task")


class EvaluateRequest(BaseModel):
    """Body of ``POST /api/v1/iterations/{id}/evaluate`` (optional): the eval batch's size."""

    model_config = ConfigDict(extra="forbid")

    pairs_per_task: int | None = Field(default=None, ge=1, le=100_000)
    """At most this many (fine-tuned, original) pairs per task, spread over the seeds; all when null."""
    labels_per_pair: int | None = Field(default=None, ge=1, le=50)
    """Labels wanted per pair; the iteration's ``labels_per_pair`` when null."""

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, values: Any) -> Any:
        if isinstance(values, dict):
            _check_keys("evaluate", values, frozenset(EVALUATE_FIELDS))
        return values


class EvaluateAccepted(BaseModel):
    iteration_id: int
    batch_id: int
    """The eval batch: pairs (fine-tuned trajectory, original trajectory) for the labeling page."""
    size: int
    job_id: int
    """The ``iteration.evaluate`` job (RM scores, diversity, t-SNE) that fills the report."""
