from __future__ import annotations

import math

import pytest
import torch
from torch.distributions import Normal, kl_divergence

from worker.training.ppo.losses import (
    adapt_learning_rate,
    clipped_policy_loss,
    diversity_loss,
    freeze,
    gaussian_kl,
    guarded_pole_term,
    value_loss,
)
from worker.training.ppo.networks import Agent


def test_clipped_policy_loss_hand_computed() -> None:
    ratios = torch.tensor([1.5, 0.5, 1.1, 0.7])
    old = torch.tensor([-1.0, -2.0, -3.0, -4.0])
    new = old + torch.log(ratios)
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0])
    # min(R A, clip(R) A): 1.2, 0.5, -1.1, -0.8 -> mean -0.05 -> loss +0.05
    loss = clipped_policy_loss(new, old, adv, clip=0.2)
    assert loss.item() == pytest.approx(0.05, abs=1e-6)


def test_value_loss_hand_computed() -> None:
    v, v_old, ret = torch.tensor([1.0, 3.0]), torch.tensor([0.0, 0.0]), torch.tensor([2.0, 2.0])
    assert value_loss(v, v_old, ret, clip=None).item() == pytest.approx(1.0)
    # clipped predictions 0.2, 0.2 -> (1.8)^2 = 3.24 dominates both unclipped errors (1.0)
    assert value_loss(v, v_old, ret, clip=0.2).item() == pytest.approx(3.24)


def test_gaussian_kl_hand_computed_and_matches_torch() -> None:
    mu_old = torch.tensor([[0.0, 0.3], [0.0, 0.0]])
    s_old = torch.tensor([[1.0, 0.5], [1.0, 1.0]])
    mu_new = torch.tensor([[1.0, 0.3], [0.0, 0.0]])
    s_new = torch.tensor([[2.0, 0.5], [1.0, 1.0]])
    # row 0: log 2 + (1 + 1) / 8 - 1/2 = 0.443147 (second dim identical -> 0); row 1: 0
    kl = gaussian_kl(mu_old, s_old, mu_new, s_new)
    assert kl.item() == pytest.approx((math.log(2.0) - 0.25) / 2, abs=1e-6)
    ref = kl_divergence(Normal(mu_old, s_old), Normal(mu_new, s_new)).sum(-1).mean()
    assert kl.item() == pytest.approx(ref.item(), abs=1e-6)


def test_adaptive_learning_rate_rule() -> None:
    assert adapt_learning_rate(3e-4, 0.05, 0.016, 1e-5, 1e-2) == pytest.approx(2e-4)
    assert adapt_learning_rate(3e-4, 0.001, 0.016, 1e-5, 1e-2) == pytest.approx(4.5e-4)
    assert adapt_learning_rate(3e-4, 0.016, 0.016, 1e-5, 1e-2) == pytest.approx(3e-4)
    assert adapt_learning_rate(1.2e-5, 1.0, 0.016, 1e-5, 1e-2) == pytest.approx(1e-5)
    assert adapt_learning_rate(8e-3, 0.001, 0.016, 1e-5, 1e-2) == pytest.approx(1e-2)
    # KL exactly 0 (first minibatch: current policy == collection policy) keeps lr, as Bi-DexHands.
    assert adapt_learning_rate(3e-4, 0.0, 0.016, 1e-5, 1e-2) == pytest.approx(3e-4)


def test_guarded_pole_term_values_and_continuity() -> None:
    log_p = torch.tensor([-3.0, -2.0, -1.0, 0.0, 5.0], requires_grad=True)
    f = guarded_pole_term(log_p, delta=1.0)
    # below L0 = -2: -1 / (1 + L); above: tangent 1 + (L + 2)
    assert f.tolist() == pytest.approx([0.5, 1.0, 2.0, 3.0, 8.0])
    f.sum().backward()
    assert log_p.grad is not None
    # d/dL -1/(1+L) = 1/(1+L)^2: 0.25 at -3, 1 at L0 from both sides, 1 above
    assert log_p.grad.tolist() == pytest.approx([0.25, 1.0, 1.0, 1.0, 1.0])


def _agent_with_mean(mean: list[float], std: float) -> Agent:
    agent = Agent(3, 2, actor_hidden=(8,), critic_hidden=(8,), init_noise_std=std)
    last = agent.actor[-1]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(mean))
    return agent


def test_diversity_loss_is_zero_for_empty_set() -> None:
    agent = _agent_with_mean([0.1, 0.0], 0.8)
    obs = torch.randn(16, 3)
    actions = agent.distribution(obs).rsample()
    loss = diversity_loss(obs, actions, [])
    assert loss.item() == 0.0
    assert not loss.requires_grad


def test_diversity_loss_value_and_gradient_moves_mean_away() -> None:
    torch.manual_seed(0)
    current = _agent_with_mean([0.3, -0.2], 0.5)
    other = freeze(_agent_with_mean([0.0, 0.0], 0.5))
    obs = torch.randn(4096, 3)
    actions = current.distribution(obs).rsample()
    loss = diversity_loss(obs, actions, [other], delta=1.0)

    ref_log_p = Normal(torch.zeros(2), torch.full((2,), 0.5)).log_prob(actions.detach()).sum(-1)
    assert loss.item() == pytest.approx(guarded_pole_term(ref_log_p, 1.0).mean().item(), rel=1e-5)

    loss.backward()
    bias = current.actor[-1].bias
    assert bias.grad is not None
    away = bias.detach() - torch.zeros(2)  # current mean minus the finished policy's mean
    # gradient descent (-grad) points away from the finished policy's mean
    assert torch.dot(-bias.grad, away).item() > 0.0
    with torch.no_grad():
        stepped = bias - 0.1 * bias.grad / bias.grad.norm()
    assert stepped.norm().item() > bias.norm().item()
    # the frozen policy gets no gradient
    assert all(p.grad is None for p in other.parameters())


def test_diversity_loss_averages_over_the_set() -> None:
    torch.manual_seed(1)
    current = _agent_with_mean([0.3, -0.2], 0.5)
    a = freeze(_agent_with_mean([0.0, 0.0], 0.5))
    b = freeze(_agent_with_mean([1.0, 1.0], 0.3))
    obs = torch.randn(64, 3)
    actions = current.distribution(obs).rsample()
    both = diversity_loss(obs, actions, [a, b]).item()
    each = (diversity_loss(obs, actions, [a]).item() + diversity_loss(obs, actions, [b]).item()) / 2
    assert both == pytest.approx(each, rel=1e-6)
