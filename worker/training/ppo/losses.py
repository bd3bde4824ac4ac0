"""The PPO loss terms, each in one place: clipped surrogate, value loss, Gaussian KL, diversity loss."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from worker.training.ppo.networks import Agent


def clipped_policy_loss(
    new_log_prob: torch.Tensor, old_log_prob: torch.Tensor, advantages: torch.Tensor, clip: float
) -> torch.Tensor:
    """-J(pi_theta) = -E[min(R A, clip(R, 1 - eps, 1 + eps) A)], R = pi_theta(a|s) / pi_old(a|s).

    All inputs `[B]` (joint log-densities); returns a scalar.
    """
    assert new_log_prob.shape == old_log_prob.shape == advantages.shape
    ratio = torch.exp(new_log_prob - old_log_prob)
    surrogate = ratio * advantages
    surrogate_clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages
    return -torch.min(surrogate, surrogate_clipped).mean()


def value_loss(
    values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    clip: float | None,
) -> torch.Tensor:
    """E[(V - R)^2]; with `clip` c: E[max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2)].

    Inputs `[B]`; returns a scalar.
    """
    assert values.shape == old_values.shape == returns.shape
    unclipped = (values - returns) ** 2
    if clip is None:
        return unclipped.mean()
    v_clipped = old_values + torch.clamp(values - old_values, -clip, clip)
    return torch.max(unclipped, (v_clipped - returns) ** 2).mean()


def gaussian_kl(
    mu_old: torch.Tensor, sigma_old: torch.Tensor, mu_new: torch.Tensor, sigma_new: torch.Tensor
) -> torch.Tensor:
    """Analytic KL(old || new) of diagonal Gaussians, summed over action dims, mean over the batch.

        KL = sum_j log(s_new / s_old) + (s_old^2 + (m_old - m_new)^2) / (2 s_new^2) - 1/2

    Inputs broadcast to `[B, act_dim]`; returns a scalar.
    """
    kl = (
        torch.log(sigma_new / sigma_old)
        + (sigma_old**2 + (mu_old - mu_new) ** 2) / (2.0 * sigma_new**2)
        - 0.5
    )
    return kl.sum(-1).mean()


def adapt_learning_rate(lr: float, kl: float, desired_kl: float, lr_min: float, lr_max: float) -> float:
    """KL > 2 * desired -> lr / 1.5; 0 < KL < desired / 2 -> lr * 1.5; kept within [lr_min, lr_max].

    KL == 0 leaves lr alone, as in Bi-DexHands / rsl_rl (`kl_mean > 0.0`): the trainer measures
    KL(collection policy || current policy) before each minibatch step, so the first minibatch of
    every iteration reads exactly 0 and, without the guard, raised lr by 1.5 every iteration for
    nothing (the schedule then ramped lr up early in each iteration and cut it back late).
    """
    if kl > 2.0 * desired_kl:
        lr = lr / 1.5
    elif 0.0 < kl < desired_kl / 2.0:
        lr = lr * 1.5
    return min(max(lr, lr_min), lr_max)


def annealed_learning_rate(initial: float, iteration: int, total_iterations: int) -> float:
    """lr of iteration k (1-based) of K: initial * (1 - (k - 1) / K), from `initial` down to initial / K."""
    return initial * (1.0 - (iteration - 1) / total_iterations)


def scheduled_log_std(initial_std: float, final_std: float, iteration: int, total_iterations: int) -> float:
    """log sigma of iteration k (1-based) of K on a log-linear schedule:

        log sigma_k = log sigma_0 + (k - 1) / (K - 1) * (log sigma_K - log sigma_0),

    from `initial_std` at k = 1 to `final_std` at k = K (K = 1: `initial_std`); a scalar shared by
    every action dimension of the state-independent std."""
    start, end = math.log(initial_std), math.log(final_std)
    if total_iterations <= 1:
        return start
    fraction = min(max((iteration - 1) / (total_iterations - 1), 0.0), 1.0)
    return start + fraction * (end - start)


def guarded_pole_term(log_p: torch.Tensor, delta: float) -> torch.Tensor:
    """-1 / (1 + log_p) for log_p <= -1 - delta, continued by its tangent line above that point.

    With L0 = -1 - delta: f(L) = 1 / (-1 - L) for L <= L0, and f(L) = 1/delta + (L - L0) / delta^2
    for L > L0. f is continuous, has a continuous first derivative, increases with L everywhere, and
    has no pole: the raw expression goes to -inf just above log_p = -1, which would reward sitting
    right at the pole, and a plain clamp would leave no gradient where the policies overlap most.
    """
    l0 = -1.0 - delta
    below = 1.0 / (-1.0 - torch.clamp(log_p, max=l0))
    above = 1.0 / delta + (log_p - l0) / delta**2
    return torch.where(log_p <= l0, below, above)


def diversity_loss(
    obs: torch.Tensor,
    actions: torch.Tensor,
    finished: Sequence[Agent],
    delta: float = 1.0,
) -> torch.Tensor:
    """Seed eq. add_loss: l_d(S) = 1/|S| sum_{i in S} E_{a ~ pi_theta(.|s)} [ -1 / (1 + log pi_i(a|s)) ].

    `obs [B, obs_dim]` are raw observations from the rollout; `actions [B, act_dim]` must be
    reparameterised samples of the current policy (`pi_theta(.|obs).rsample()`), so the gradient
    reaches theta through a. `finished` are the frozen policies S of the same task; each evaluates
    the sample with its own observation normaliser.

    Scale of log pi_i: the joint log-density over all action dimensions (the sum over dims, what
    log pi_i(a|s) means literally and what Bi-DexHands' `actions_log_prob` is), not a per-dimension
    mean. For policies that differ the joint log-density is far below -1 (about -1.2 * act_dim at
    std 0.8) and the term is a small positive number, ~1 / |log pi_i|, that shrinks as pi_theta moves
    away from pi_i; it becomes a strong push only when pi_theta's samples are likely under pi_i.

    Guard: above log pi_i = -1 - delta the expression is continued linearly (`guarded_pole_term`),
    so the loss is finite and keeps pushing pi_theta away from pi_i where they overlap.

    Empty S -> exactly zero (a scalar with no graph). Returns a scalar.
    """
    if len(finished) == 0:
        return torch.zeros((), dtype=actions.dtype, device=actions.device)
    assert obs.dim() == 2 and actions.dim() == 2 and obs.shape[0] == actions.shape[0]
    terms = [guarded_pole_term(pi_i.log_prob(obs, actions), delta).mean() for pi_i in finished]
    return torch.stack(terms).mean()


def freeze(agent: Agent) -> Agent:
    """Put a finished policy in eval mode without gradients (S in Alg. 1)."""
    agent.eval()
    for p in agent.parameters():
        p.requires_grad_(False)
    return agent
