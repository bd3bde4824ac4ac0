"""Rollout storage, preallocated with its shapes (`[T, N, ...]`, T = rollout_steps, N = num_envs)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch


@dataclass
class Minibatch:
    """Flattened transitions `[B, ...]` for one optimisation step."""

    obs: torch.Tensor
    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    mu: torch.Tensor
    sigma: torch.Tensor


class RolloutBuffer:
    """One iteration of experience. `rewards` hold the (possibly shaped) reward that PPO optimises;
    `task_rewards` the task reward, kept for the metrics; GAE sees `rewards + bootstrap`."""

    def __init__(
        self, num_steps: int, num_envs: int, obs_dim: int, act_dim: int, device: torch.device | str = "cpu"
    ) -> None:
        T, N = num_steps, num_envs
        self.num_steps, self.num_envs, self.device = T, N, torch.device(device)

        def zeros(*shape: int) -> torch.Tensor:
            return torch.zeros(*shape, device=self.device)

        self.obs = zeros(T, N, obs_dim)
        self.actions = zeros(T, N, act_dim)
        self.log_probs = zeros(T, N)
        self.values = zeros(T, N)
        self.rewards = zeros(T, N)
        self.task_rewards = zeros(T, N)
        self.dones = zeros(T, N)
        self.bootstrap = zeros(T, N)
        """gamma * V(final_obs) on time-out steps when `bootstrap_truncated`, else 0."""
        self.mu = zeros(T, N, act_dim)
        self.sigma = zeros(T, N, act_dim)
        self.advantages = zeros(T, N)
        self.returns = zeros(T, N)

    def minibatches(self, num_minibatches: int, generator: torch.Generator) -> Iterator[Minibatch]:
        """Yield `num_minibatches` disjoint random minibatches covering the whole batch."""
        B = self.num_steps * self.num_envs
        size = B // num_minibatches
        flat = {
            "obs": self.obs.reshape(B, -1),
            "actions": self.actions.reshape(B, -1),
            "log_probs": self.log_probs.reshape(B),
            "values": self.values.reshape(B),
            "advantages": self.advantages.reshape(B),
            "returns": self.returns.reshape(B),
            "mu": self.mu.reshape(B, -1),
            "sigma": self.sigma.reshape(B, -1),
        }
        perm = torch.randperm(B, generator=generator).to(self.device)  # CPU generator on any device
        for k in range(num_minibatches):
            idx = perm[k * size : (k + 1) * size]
            yield Minibatch(**{name: t[idx] for name, t in flat.items()})
