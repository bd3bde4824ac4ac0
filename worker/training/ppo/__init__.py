"""PPO with the diversity loss (seed eq. add_loss, Alg. 1): training, checkpoints, evaluation, collection."""

from worker.training.ppo.checkpoints import (
    kept_checkpoints,
    latest_checkpoint,
    list_checkpoints,
    load_agent,
    load_checkpoint,
)
from worker.training.ppo.collect import (
    EvalResult,
    collect_trajectories,
    evaluate_checkpoint,
    evaluate_policy,
)
from worker.training.ppo.config import TASK_OVERRIDES, PPOConfig, config_for_task
from worker.training.ppo.envs import RewardTransform, VecEnv
from worker.training.ppo.losses import diversity_loss
from worker.training.ppo.networks import Agent
from worker.training.ppo.trainer import TrainResult, train_policy, train_policy_set

__all__ = [
    "TASK_OVERRIDES",
    "Agent",
    "EvalResult",
    "PPOConfig",
    "RewardTransform",
    "TrainResult",
    "VecEnv",
    "collect_trajectories",
    "config_for_task",
    "diversity_loss",
    "evaluate_checkpoint",
    "evaluate_policy",
    "kept_checkpoints",
    "latest_checkpoint",
    "list_checkpoints",
    "load_agent",
    "load_checkpoint",
    "train_policy",
    "train_policy_set",
]
