"""Gaussian actor, critic and the observation normaliser, bundled as one `Agent` module.

The actor outputs the mean of a diagonal Gaussian; the log-std is a state-independent parameter
initialised to log(init_noise_std) (Bi-DexHands). Both MLPs use ELU. The normaliser lives inside the
agent (as buffers), so the weights file of a checkpoint carries it and a frozen policy of Alg. 1
normalises observations with its own statistics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

from worker.training.ppo.config import PPOConfig


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, out_gain: float) -> nn.Sequential:
    """in_dim -> hidden... (ELU) -> out_dim; orthogonal init, gain sqrt(2) inside, `out_gain` last."""
    layers: list[nn.Module] = []
    last = in_dim
    for h in hidden:
        lin = nn.Linear(last, h)
        nn.init.orthogonal_(lin.weight, math.sqrt(2.0))
        nn.init.zeros_(lin.bias)
        layers += [lin, nn.ELU()]
        last = h
    out = nn.Linear(last, out_dim)
    nn.init.orthogonal_(out.weight, out_gain)
    nn.init.zeros_(out.bias)
    layers.append(out)
    return nn.Sequential(*layers)


class ObsNormalizer(nn.Module):
    """Running mean/variance (parallel Welford) and clipping to +-clip.

    With `enabled=False` it only clips. Statistics change only through `update`, which the trainer
    calls once per iteration after the update, so collection and update of one iteration see the
    same normalisation.
    """

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, obs_dim: int, clip: float, enabled: bool, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip = float(clip)
        self.enabled = bool(enabled)
        self.eps = eps
        self.register_buffer("mean", torch.zeros(obs_dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(obs_dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, obs: torch.Tensor) -> None:
        """Fold a batch `obs [B, obs_dim]` (raw observations) into the running statistics."""
        if not self.enabled:
            return
        x = obs.reshape(-1, self.mean.shape[0]).to(torch.float64)
        b_mean, b_var, b_count = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta = b_mean - self.mean
        tot = self.count + b_count
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / tot
        self.mean.copy_(self.mean + delta * b_count / tot)
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.enabled:
            obs = ((obs - self.mean) / torch.sqrt(self.var + self.eps)).to(torch.float32)
        return obs.clamp(-self.clip, self.clip)


class Agent(nn.Module):
    """Actor-critic: `actor(obs) -> mean [B, act_dim]`, `log_std [act_dim]`, `critic(obs) -> [B]`.

    All public methods take raw observations; normalisation and clipping happen inside.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        actor_hidden: Sequence[int] = (1024, 1024, 512),
        critic_hidden: Sequence[int] = (1024, 1024, 512),
        init_noise_std: float = 0.8,
        obs_clip: float = 5.0,
        normalize_obs: bool = False,
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.obs_norm = ObsNormalizer(obs_dim, obs_clip, normalize_obs)
        self.actor = mlp(obs_dim, actor_hidden, act_dim, out_gain=0.01)
        self.critic = mlp(obs_dim, critic_hidden, 1, out_gain=1.0)
        self.log_std = nn.Parameter(torch.full((act_dim,), math.log(init_noise_std)))

    def distribution(self, obs: torch.Tensor) -> Normal:
        """pi(.|s) as a diagonal Normal with `batch_shape [B, act_dim]` (sum log_prob over dim -1)."""
        mean = self.actor(self.obs_norm(obs))
        return Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """V(s) `[B]`."""
        return self.critic(self.obs_norm(obs)).squeeze(-1)

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Joint log-density over all action dimensions `[B]`."""
        return self.distribution(obs).log_prob(actions).sum(-1)

    @torch.no_grad()
    def numpy_log_prob(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """`log pi(a|s) [N]` (joint) from numpy arrays: the `log_prob_fn` of the reward hook."""
        dev = self.log_std.device
        o = torch.as_tensor(obs, dtype=torch.float32, device=dev)
        a = torch.as_tensor(actions, dtype=torch.float32, device=dev)
        return self.log_prob(o, a).cpu().numpy()

    @torch.no_grad()
    def act(
        self, obs: np.ndarray, deterministic: bool = False, generator: torch.Generator | None = None
    ) -> np.ndarray:
        """Actions for env stepping, float32 `[N, act_dim]`: the mean or a sample, clipped to [-1, 1]."""
        dist = self.distribution(torch.as_tensor(obs, dtype=torch.float32, device=self.log_std.device))
        a = dist.mean
        if not deterministic:
            a = a + dist.stddev * torch.randn(a.shape, generator=generator).to(a.device)
        return a.clamp(-1.0, 1.0).cpu().numpy().astype(np.float32)


def agent_from_config(cfg: PPOConfig, obs_dim: int, act_dim: int) -> Agent:
    """Build the `Agent` a `PPOConfig` describes."""
    return Agent(
        obs_dim,
        act_dim,
        actor_hidden=cfg.actor_hidden,
        critic_hidden=cfg.critic_hidden,
        init_noise_std=cfg.init_noise_std,
        obs_clip=cfg.obs_clip,
        normalize_obs=cfg.normalize_obs,
    )
