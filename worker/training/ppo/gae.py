"""Generalised advantage estimation, in one function."""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_value: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages A_t and returns R_t = A_t + V(s_t), both `[T, N]`.

        delta_t = r_t + gamma * V(s_{t+1}) * (1 - d_t) - V(s_t)
        A_t     = delta_t + gamma * lam * (1 - d_t) * A_{t+1}

    `rewards`, `values`, `dones` are `[T, N]`; `dones[t]` says the episode ended with step t (the
    env auto-reset, so s_{t+1} belongs to a new episode and is not bootstrapped). `last_value [N]`
    is V(s_T), the observation after the rollout. Time-outs are treated as terminal, as in Bi-DexHands.
    """
    T, N = rewards.shape
    assert values.shape == (T, N) and dones.shape == (T, N) and last_value.shape == (N,)
    not_done = 1.0 - dones.float()
    advantages = torch.zeros_like(rewards)
    next_adv = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(T)):
        delta = rewards[t] + gamma * next_value * not_done[t] - values[t]
        next_adv = delta + gamma * lam * not_done[t] * next_adv
        advantages[t] = next_adv
        next_value = values[t]
    return advantages, advantages + values
