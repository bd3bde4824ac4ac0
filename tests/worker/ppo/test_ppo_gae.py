from __future__ import annotations

import torch

from worker.training.ppo.gae import compute_gae


def test_gae_matches_hand_computed_example() -> None:
    # gamma 0.9, lambda 0.5. env 0 never ends; env 1 ends with step t=1.
    rewards = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    values = torch.tensor([[0.5, 0.5], [1.0, 1.0], [1.5, 1.5]])
    dones = torch.tensor([[0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    last_value = torch.tensor([2.0, 2.0])
    adv, ret = compute_gae(rewards, values, dones, last_value, gamma=0.9, lam=0.5)
    # env 0: d2 = 3 + .9*2 - 1.5 = 3.3; d1 = 2 + .9*1.5 - 1 = 2.35; d0 = 1 + .9*1 - .5 = 1.4
    #        A2 = 3.3, A1 = 2.35 + .45*3.3 = 3.835, A0 = 1.4 + .45*3.835 = 3.12575
    # env 1: A2 = 3.3; d1 = 2 - 1 = 1.0 (no bootstrap across the reset), A1 = 1.0; A0 = 1.4 + .45 = 1.85
    expected = torch.tensor([[3.12575, 1.85], [3.835, 1.0], [3.3, 3.3]])
    assert torch.allclose(adv, expected, atol=1e-6)
    assert torch.allclose(ret, expected + values, atol=1e-6)


def test_gae_with_lambda_one_is_discounted_return_minus_value() -> None:
    rewards = torch.tensor([[1.0], [1.0], [1.0]])
    values = torch.tensor([[0.2], [0.1], [0.3]])
    dones = torch.zeros(3, 1)
    adv, ret = compute_gae(rewards, values, dones, torch.tensor([0.0]), gamma=0.5, lam=1.0)
    assert torch.allclose(ret[:, 0], torch.tensor([1.75, 1.5, 1.0]))
    assert torch.allclose(adv[:, 0], torch.tensor([1.55, 1.4, 0.7]))
