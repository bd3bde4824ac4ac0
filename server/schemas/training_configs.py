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


PRESET_NAMES: tuple[str, ...] = get_args(Preset)
LABELER_MODEL_NAMES: tuple[str, ...] = get_args(LabelerModel)
