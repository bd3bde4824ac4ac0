import math

import pytest
import torch

from worker.training.rm.loss import bradley_terry_loss, preference_probability


def test_loss_equals_hand_computed_value() -> None:
    r1 = torch.tensor([0.5, -0.2])
    r2 = torch.tensor([0.1, 0.3])
    # d = (0.4, -0.5): -log sigmoid(0.4) = log(1 + e^-0.4) = 0.5130152524,
    #                  -log sigmoid(-0.5) = log(1 + e^0.5) = 0.9740769842; mean = 0.7435461183
    assert bradley_terry_loss(r1, r2).item() == pytest.approx(0.7435461183, abs=1e-6)
    assert bradley_terry_loss(r1, r2, torch.ones(2)).item() == pytest.approx(0.7435461183, abs=1e-6)


def test_soft_target_is_cross_entropy() -> None:
    # p = 0.5, d = 0.4: 0.5 * (log(1 + e^-0.4) + log(1 + e^0.4)) = 0.7130152524
    loss = bradley_terry_loss(torch.tensor([0.4]), torch.tensor([0.0]), torch.tensor([0.5]))
    assert loss.item() == pytest.approx(0.7130152524, abs=1e-6)
    assert bradley_terry_loss(torch.zeros(3), torch.zeros(3), torch.full((3,), 0.5)).item() == pytest.approx(
        math.log(2), abs=1e-7
    )


def test_overflow_guard_gives_finite_loss_and_gradient() -> None:
    r1 = torch.tensor([-200.0, 200.0, -1e4], requires_grad=True)
    r2 = torch.zeros(3)
    loss = bradley_terry_loss(r1, r2)
    naive = -torch.log(torch.sigmoid(r1 - r2)).mean()
    assert math.isinf(naive.item())  # what the guard prevents
    assert loss.item() == pytest.approx((200.0 + 0.0 + 1e4) / 3, rel=1e-6)
    loss.backward()
    assert r1.grad is not None and torch.isfinite(r1.grad).all()
    torch.testing.assert_close(r1.grad, torch.tensor([-1 / 3, 0.0, -1 / 3]))


def test_shape_mistakes_raise() -> None:
    with pytest.raises(ValueError, match=r"\[B\]"):
        bradley_terry_loss(torch.zeros(4, 1), torch.zeros(4))
    with pytest.raises(ValueError, match="target"):
        bradley_terry_loss(torch.zeros(4), torch.zeros(4), torch.zeros(4, 1))


def test_preference_probability() -> None:
    p = preference_probability(torch.tensor([1.0, 0.0]), torch.tensor([-1.0, 0.0]))
    torch.testing.assert_close(p, torch.tensor([1 / (1 + math.exp(-2.0)), 0.5]))
