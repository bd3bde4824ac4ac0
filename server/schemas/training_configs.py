"""Types and ranges of the training configs an iteration carries (``ppo``, ``finetune``, ``rm``).

The worker's dataclasses (``PPOConfig``, ``FinetuneRewardConfig``, ``RMTrainConfig``) hold the
defaults; the API process never imports them, so the fields an admin may set are typed here and
``tests/server/test_iterations.py`` checks that the names agree and that every worker default
passes. A value outside these ranges would only fail later inside a worker, or train for years.

The upper bounds of the budgets and sizes in `SETTING_BOUNDS` are settings
(``DEXPREFS_MAX_NUM_ENVS``, ...), so the models give those fields only their type and lower bound
and `setting_bound_problem` checks them against the settings the server runs with.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, StrictBool, ValidationError

if TYPE_CHECKING:
    from server.config import Settings

Positive = Annotated[float, Field(gt=0)]
Fraction = Annotated[float, Field(ge=0, le=1)]
Hidden = Annotated[list[Annotated[int, Field(ge=1, le=8192)]], Field(min_length=1, max_length=8)]
Device = Annotated[str, Field(pattern=r"^(cpu|cuda(:[0-9]{1,2})?)$")]


Preset = Literal["paper", "cpu"]
"""``worker.training.ppo.config.PRESETS`` by name (a test keeps the two equal)."""

LabelerModel = Literal["none", "mistake", "temperature"]
"""``worker.training.rm.labelers.LABELER_MODELS`` (a test keeps the two equal)."""


class _Overrides(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class PPOOverrides(_Overrides):
    """``PPOConfig`` fields (less ``task`` and ``seed``), plus the preset and an env-step budget."""

    preset: Preset | None = None
    env_steps: Annotated[int, Field(ge=1)] | None = None
    num_envs: Annotated[int, Field(ge=1)] | None = None
    total_iterations: Annotated[int, Field(ge=1)] | None = None
    device: Device | None = None
    sim_backend: Literal["mujoco", "warp"] | None = None
    sim_device: Device | None = None
    rollout_steps: Annotated[int, Field(ge=1)] | None = None
    gamma: Annotated[float, Field(gt=0, le=1)] | None = None
    gae_lambda: Fraction | None = None
    bootstrap_truncated: StrictBool | None = None
    success_bonus: Annotated[float, Field(ge=0, le=100)] | None = None
    num_epochs: Annotated[int, Field(ge=1, le=100)] | None = None
    num_minibatches: Annotated[int, Field(ge=1, le=4096)] | None = None
    clip_range: Annotated[float, Field(gt=0, le=1)] | None = None
    clip_value_loss: StrictBool | None = None
    value_loss_coef: Annotated[float, Field(ge=0, le=100)] | None = None
    entropy_coef: Annotated[float, Field(ge=0, le=10)] | None = None
    max_grad_norm: Annotated[float, Field(gt=0, le=1000)] | None = None
    normalize_advantages: StrictBool | None = None
    learning_rate: Annotated[float, Field(gt=0, le=1)] | None = None
    adaptive_lr: StrictBool | None = None
    anneal_lr: StrictBool | None = None
    desired_kl: Annotated[float, Field(gt=0, le=10)] | None = None
    lr_min: Annotated[float, Field(gt=0, le=1)] | None = None
    lr_max: Annotated[float, Field(gt=0, le=1)] | None = None
    init_optimizer: StrictBool | None = None
    noise_std_from_start: StrictBool | None = None
    actor_hidden: Hidden | None = None
    critic_hidden: Hidden | None = None
    init_noise_std: Annotated[float, Field(gt=0, le=10)] | None = None
    final_noise_std: Annotated[float, Field(gt=0, le=10)] | None = None
    obs_clip: Annotated[float, Field(gt=0, le=1000)] | None = None
    normalize_obs: StrictBool | None = None
    variant: Literal["none", "entropy", "diversity"] | None = None
    zeta: Annotated[float, Field(ge=0, le=100)] | None = None
    xi: Annotated[float, Field(ge=0, le=100)] | None = None
    diversity_delta: Annotated[float, Field(gt=0, le=100)] | None = None
    checkpoint_every: Annotated[int, Field(ge=1, le=10_000_000)] | None = None
    eval_episodes: Annotated[int, Field(ge=0)] | None = None
    eval_deterministic: StrictBool | None = None
    keep_success_threshold: Fraction | None = None


class FinetuneOverrides(_Overrides):
    """``FinetuneRewardConfig`` fields."""

    variant: Literal["task", "rm", "kl_ablation", "reward_engineering"] | None = None
    alpha: Annotated[float, Field(ge=0, le=100)] | None = None
    adaptive_c: StrictBool | None = None
    c_decay: Annotated[float, Field(ge=0, lt=1)] | None = None
    beta: Annotated[float, Field(ge=0, le=10_000)] | None = None
    c5: Annotated[float, Field(ge=0, le=100)] | None = None
    c6: Annotated[float, Field(ge=0, le=100)] | None = None
    task_reward_scale: Annotated[float, Field(gt=0, le=1e6)] | None = None


class RMOverrides(_Overrides):
    """``RMTrainConfig`` fields, plus ``ensemble_size``."""

    window: Annotated[int, Field(ge=1, le=1000)] | None = None
    lr: Annotated[float, Field(gt=0, le=1)] | None = None
    batch_size: Annotated[int, Field(ge=1)] | None = None
    lr_step_size: Annotated[int, Field(ge=1, le=10_000_000)] | None = None
    lr_gamma: Annotated[float, Field(gt=0, le=1)] | None = None
    max_steps: Annotated[int, Field(ge=1)] | None = None
    not_sure: Literal["drop", "soft"] | None = None
    val_fraction: Annotated[float, Field(ge=0, le=0.9)] | None = None
    split_salt: Annotated[str, Field(min_length=1, max_length=64)] | None = None
    early_stopping: StrictBool | None = None
    eval_every: Annotated[int, Field(ge=1, le=10_000_000)] | None = None
    patience: Annotated[int, Field(ge=1, le=1_000_000)] | None = None
    min_delta: Annotated[float, Field(ge=0, le=1)] | None = None
    eval_batch_size: Annotated[int, Field(ge=1, le=10_000_000)] | None = None
    progress_every: Annotated[int, Field(ge=1, le=10_000_000)] | None = None
    checkpoint_every: Annotated[int, Field(ge=0, le=10_000_000)] | None = None
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] | None = None
    device: Device | None = None
    labeler_model: LabelerModel | None = None
    labeler_lr: Annotated[float, Field(gt=0, le=10)] | None = None
    ensemble_size: Annotated[int, Field(ge=1)] | None = None


def checked_overrides(name: str, model: type[_Overrides], values: dict[str, Any]) -> dict[str, Any]:
    """``values`` as the client sent them, once every field has its type and range; else ValueError
    naming ``name.field`` and the first problem."""
    try:
        model.model_validate(values)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(part) for part in first["loc"])
        raise ValueError(f"{name}.{where}: {first['msg']}") from None
    return values


_PPO_SETTING_BOUNDS = {
    "env_steps": "max_env_steps",
    "total_iterations": "max_total_iterations",
    "num_envs": "max_num_envs",
    "rollout_steps": "max_rollout_steps",
    "eval_episodes": "max_eval_episodes",
}
SETTING_BOUNDS: dict[type[_Overrides], dict[str, str]] = {
    PPOOverrides: _PPO_SETTING_BOUNDS,
    FinetuneOverrides: {},
    RMOverrides: {
        "max_steps": "max_rm_steps",
        "batch_size": "max_rm_batch_size",
        "ensemble_size": "max_rm_ensemble_size",
    },
}
"""Per model, field -> the `Settings` attribute that holds its upper bound."""


def setting_bound_problem(
    name: str, model: type[_Overrides], values: Mapping[str, Any], settings: Settings
) -> str | None:
    """The first field of ``values`` (already checked by `checked_overrides`) above its bound in
    ``settings``, as a message naming ``name.field`` and the setting; None when all fit."""
    for field, setting in SETTING_BOUNDS[model].items():
        value = values.get(field)
        bound = getattr(settings, setting)
        if value is not None and value > bound:
            return (
                f"{name}.{field}: Input should be less than or equal to {bound} "
                f"(DEXPREFS_{setting.upper()} raises the bound)"
            )
    return None


PPO_BUDGET_FIELDS = ("env_steps", "total_iterations")
"""The two ways to give a PPO budget; a block names at most one."""


def finetune_ppo_config(ppo: Mapping[str, Any], finetune_ppo: Mapping[str, Any]) -> dict[str, Any]:
    """The fine-tunes' PPO overrides: the iteration's ``ppo`` under its ``finetune_ppo``. A budget
    given in ``finetune_ppo`` (in env steps or iterations) replaces the originals' budget instead of
    sitting beside it.

    The originals' ``variant`` (Alg. 1's diversity or entropy term) is not passed on: a fine-tune
    optimises the fine-tuning reward alone (eq. 3) unless ``finetune_ppo`` names a variant. With
    it passed on, each fine-tune after the first of a set also pushes away from its siblings: in
    the lr 1e-4 study (the same originals and seeds both times) the second original's fine-tunes
    kept 0.73 (Policy+RM) and 0.39 (task-only) without the term and 0.33 and 0.03 with it
    (docs/experiments/2026-12-22-study-finetune-lr-1e-4-no-diversity)."""
    base = {key: value for key, value in ppo.items() if key != "variant"}
    if any(key in finetune_ppo for key in PPO_BUDGET_FIELDS):
        for key in PPO_BUDGET_FIELDS:
            base.pop(key, None)
    return {**base, **finetune_ppo}


PPO_CHECKED_DEFAULTS: dict[str, Any] = {
    "num_envs": 64,
    "rollout_steps": 8,
    "num_minibatches": 4,
    "adaptive_lr": True,
    "anneal_lr": False,
    "lr_min": 1e-5,
    "lr_max": 1e-2,
    "noise_std_from_start": False,
}
"""The ``PPOConfig`` defaults of the fields that `ppo_consistency_problem` reads. With
`PPO_CHECKED_PRESETS` and `PPO_CHECKED_TASKS` they resolve a block as the worker's
``config_for_task`` does (dataclass defaults, then the preset, then the task's overrides, then the
block); ``tests/server/test_iterations.py`` checks the three against the worker for every preset
and task."""
PPO_CHECKED_PRESETS: dict[str, dict[str, Any]] = {"paper": {}, "cpu": {"adaptive_lr": False}}
"""Those fields as each preset of ``worker.training.ppo.config.PRESETS`` sets them."""
PPO_CHECKED_TASKS: dict[str, dict[str, Any]] = {
    "LiftUnderarm": {"rollout_steps": 20},
    "BlockStack": {"num_minibatches": 8},
}
"""Those fields as ``worker.training.ppo.config.TASK_OVERRIDES`` sets them."""


def resolved_ppo_values(task: str, block: Mapping[str, Any]) -> dict[str, Any]:
    """The `PPO_CHECKED_DEFAULTS` fields of the ``PPOConfig`` that the worker builds for ``task``
    from ``block`` (a ``ppo`` block, or `finetune_ppo_config`'s merge)."""
    preset = str(block.get("preset", "paper"))
    values = {
        **PPO_CHECKED_DEFAULTS,
        **PPO_CHECKED_PRESETS.get(preset, {}),
        **PPO_CHECKED_TASKS.get(task, {}),
    }
    return values | {key: block[key] for key in PPO_CHECKED_DEFAULTS if key in block}


def ppo_consistency_problem(name: str, task: str, block: Mapping[str, Any], has_start: bool) -> str | None:
    """The first combination of fields that would make the worker's ``PPOConfig`` or trainer
    refuse ``block`` for ``task`` (hours later, inside a job), as a message naming ``name.field``;
    None when it is consistent. ``has_start``: the policies start from a checkpoint (a fine-tune,
    or ``originals_from``)."""
    values = resolved_ppo_values(task, block)
    preset = str(block.get("preset", "paper"))
    if values["anneal_lr"] and values["adaptive_lr"]:
        source = "it sets" if "adaptive_lr" in block else f"the {preset} preset sets"
        return (
            f"{name}.anneal_lr: annealing needs adaptive_lr false, and {source} adaptive_lr true "
            f"for {task} (the adaptive-KL schedule sets the lr itself); send adaptive_lr: false"
        )
    transitions = values["num_envs"] * values["rollout_steps"]
    if transitions % values["num_minibatches"]:
        return (
            f"{name}.num_minibatches: {values['num_minibatches']} does not divide the "
            f"{values['num_envs']} x {values['rollout_steps']} = {transitions} transitions of a "
            f"{task} iteration (num_envs x rollout_steps)"
        )
    if values["lr_min"] > values["lr_max"]:
        return f"{name}.lr_min: {values['lr_min']:g} is above lr_max {values['lr_max']:g}"
    if values["noise_std_from_start"] and not has_start:
        return (
            f"{name}.noise_std_from_start: the {task} originals start from scratch, and it holds a "
            "start checkpoint's action std (give the task originals_from, or leave it to finetune_ppo)"
        )
    return None


PRESET_NAMES: tuple[str, ...] = get_args(Preset)
LABELER_MODEL_NAMES: tuple[str, ...] = get_args(LabelerModel)
