"""Subprocess body of the resume test: train the toy task "forever", checkpointing every 2 iterations."""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from conftest import load_toy_env  # noqa: E402

from worker.training.ppo import PPOConfig, train_policy  # noqa: E402


def config(total_iterations: int) -> PPOConfig:
    return PPOConfig(
        task="toy",
        num_envs=8,
        rollout_steps=8,
        actor_hidden=(16,),
        critic_hidden=(16,),
        total_iterations=total_iterations,
        checkpoint_every=2,
        eval_episodes=0,
        seed=5,
    )


if __name__ == "__main__":
    torch.set_num_threads(1)
    train_policy(config(1_000_000), sys.argv[1], env_factory=load_toy_env().make_toy)
