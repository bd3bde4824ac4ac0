"""Labeler models of the RM loss: the equations, their parameters, and eps recovered from known flips."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from worker.training.rm.ensemble import train_ensemble
from worker.training.rm.export import read_card, train_and_save
from worker.training.rm.labelers import INITIAL_EPS, LABELER_MODELS, LabelerNoise
from worker.training.rm.loss import bradley_terry_loss, mistake_model_loss, temperature_model_loss
from worker.training.rm.model import RewardModel
from worker.training.rm.synthetic import flipped_linear_labels, random_linear_reward, true_preferences
from worker.training.rm.trainer import RMTrainConfig, evaluate, train_reward_model
from worker.training.rm.windows import LabelledPair, build_window_dataset

FLIP_RATES = (0.0, 0.2, 0.4)
# Long enough for the labels' eps to settle: the learning rates halve every 150 steps, so the
# last steps' noise on eps is small. Both arms train the same steps and return their final weights.
RECOVERY = RMTrainConfig(
    batch_size=256, max_steps=400, lr=2e-3, lr_step_size=150, eval_every=100, early_stopping=False
)


def test_mistake_loss_is_bradley_terry_at_eps_zero() -> None:
    delta = torch.tensor([-300.0, -4.0, -0.3, 0.0, 0.7, 5.0, 90.0])
    eps = torch.zeros(7)
    assert torch.equal(mistake_model_loss(delta, eps), bradley_terry_loss(delta, torch.zeros(7)))
    soft = torch.tensor([1.0, 0.5, 1.0, 0.5, 1.0, 0.5, 1.0])
    assert torch.equal(mistake_model_loss(delta, eps, soft), bradley_terry_loss(delta, torch.zeros(7), soft))

    d = delta.clone().requires_grad_(True)
    mistake_model_loss(d, eps).backward()
    d_bt = delta.clone().requires_grad_(True)
    bradley_terry_loss(d_bt, torch.zeros(7)).backward()
    assert d.grad is not None and torch.equal(d.grad, d_bt.grad)


def test_mistake_loss_at_eps_half_is_constant_with_no_gradient_for_the_rm() -> None:
    delta = torch.linspace(-60.0, 60.0, 121, requires_grad=True)
    loss = mistake_model_loss(delta, torch.full((121,), 0.5))
    assert loss.item() == pytest.approx(math.log(2), abs=1e-7)
    loss.backward()
    assert delta.grad is not None and delta.grad.abs().max().item() < 1e-9

    # Through a real RM: delta from its window scores, every weight gets a zero gradient.
    torch.manual_seed(3)
    model = RewardModel()
    windows = torch.rand(2, 16, 352) * 2 - 1
    r = model(windows)  # [2, 16]
    model_delta = (r[0] - r[1]).reshape(4, 4).sum(dim=1)  # four labels of four windows each
    soft = torch.tensor([1.0, 0.5, 1.0, 1.0])
    half = mistake_model_loss(model_delta, torch.full((4,), 0.5), soft)
    assert half.item() == pytest.approx(math.log(2), abs=1e-7)
    half.backward()
    assert max(p.grad.abs().max().item() for p in model.parameters() if p.grad is not None) < 1e-8


def test_mistake_and_temperature_losses_by_hand() -> None:
    # delta 1, eps 0.1: P = 0.9 sigmoid(1) + 0.1 sigmoid(-1) = 0.9 * 0.7310585786 + 0.1 * 0.2689414214
    p = 0.9 * 0.7310585786 + 0.1 * 0.2689414214
    assert mistake_model_loss(torch.tensor([1.0]), torch.tensor([0.1])).item() == pytest.approx(
        -math.log(p), abs=1e-6
    )
    # Soft 0.5: -0.5 log P - 0.5 log(1 - P)
    soft = mistake_model_loss(torch.tensor([1.0]), torch.tensor([0.1]), torch.tensor([0.5]))
    assert soft.item() == pytest.approx(-0.5 * math.log(p) - 0.5 * math.log(1 - p), abs=1e-6)
    # A flip probability makes a confident wrong prediction cost about -log(eps), not |delta|.
    assert mistake_model_loss(torch.tensor([-1e4]), torch.tensor([0.1])).item() == pytest.approx(
        -math.log(0.1), abs=1e-6
    )

    delta = torch.tensor([-2.0, 0.5, 3.0])
    assert torch.equal(
        temperature_model_loss(delta, torch.ones(3)), bradley_terry_loss(delta, torch.zeros(3))
    )
    beta = torch.tensor([0.5, 2.0, 4.0])
    expected = -torch.log(torch.sigmoid(beta * delta)).mean()
    torch.testing.assert_close(temperature_model_loss(delta, beta), expected)
    with pytest.raises(ValueError, match=r"\[B\]"):
        mistake_model_loss(torch.zeros(3), torch.zeros(2))
    with pytest.raises(ValueError, match="target"):
        temperature_model_loss(torch.zeros(3), torch.ones(3), torch.ones(2))


def test_labeler_parameters_start_small_and_stay_in_range() -> None:
    mistake = LabelerNoise("mistake", [7, None, 3])
    torch.testing.assert_close(mistake.values(), torch.full((3,), INITIAL_EPS))
    with torch.no_grad():
        mistake.raw.copy_(torch.tensor([-80.0, 0.0, 80.0]))
    eps = mistake.values()
    assert eps.min().item() >= 0 and eps.max().item() <= 0.5 and eps[1].item() == 0.25
    assert mistake.indices([3, 7, None, 3]).tolist() == [2, 0, 1, 2]
    with pytest.raises(KeyError):
        mistake.indices([99])
    temperature = LabelerNoise("temperature", ["u"])
    assert temperature.values().tolist() == [1.0]
    with pytest.raises(ValueError, match="labeler model"):
        LabelerNoise("none", ["u"])
    assert LABELER_MODELS == ("none", "mistake", "temperature")


@pytest.fixture(scope="module")
def flipped() -> tuple[list[LabelledPair], list]:
    """700 pairs, each answered by three labelers who flip exactly 0 %, 20 % and 40 % of their
    answers (2100 labels), and 500 noiseless held-out pairs of the same linear reward."""
    rng = np.random.default_rng(0)
    reward = random_linear_reward(rng)
    labels = flipped_linear_labels(rng, reward, 700, FLIP_RATES)
    held_out = true_preferences(np.random.default_rng(1), reward, 500)
    return labels, held_out


def test_eps_is_recovered_from_known_flip_rates_and_accuracy_is_not_worse(flipped) -> None:
    torch.set_num_threads(1)
    labels, held_out = flipped
    test_windows = build_window_dataset(held_out)
    plain = train_reward_model(labels, RECOVERY)
    mistake = train_reward_model(labels, dataclasses.replace(RECOVERY, labeler_model="mistake"))

    assert plain.labeler_estimates is None and "val_labeler_loss" not in plain.metrics
    estimates = mistake.labeler_estimates
    assert estimates is not None and estimates["model"] == "mistake" and estimates["parameter"] == "eps"
    eps = {row["labeler_id"]: row["eps"] for row in estimates["labelers"]}
    print("recovered eps", eps)
    assert sorted(eps) == [0, 1, 2]
    for labeler, rate in enumerate(FLIP_RATES):
        assert eps[labeler] == pytest.approx(rate, abs=0.05), (labeler, eps)
    # Each labeler answered every training pair once.
    assert {row["labels"] for row in estimates["labelers"]} == {mistake.data_summary["train_pairs"] // 3}
    assert math.isfinite(mistake.metrics["val_labeler_loss"])

    plain_accuracy = evaluate(plain.model, test_windows)["pair_accuracy"]
    mistake_accuracy = evaluate(mistake.model, test_windows)["pair_accuracy"]
    print("held-out accuracy against the truth: none", plain_accuracy, "mistake", mistake_accuracy)
    assert mistake_accuracy >= plain_accuracy
    assert mistake_accuracy > 0.9


def test_temperature_ranks_the_labelers_by_their_noise(flipped) -> None:
    torch.set_num_threads(1)
    labels, _ = flipped
    config = dataclasses.replace(RECOVERY, labeler_model="temperature", max_steps=250, lr_step_size=100)
    result = train_reward_model(labels, config)
    assert result.labeler_estimates is not None and result.labeler_estimates["parameter"] == "beta"
    beta = {row["labeler_id"]: row["beta"] for row in result.labeler_estimates["labelers"]}
    print("temperature beta", beta)
    # The oracle is the most decisive; the 40 % flipper is closest to a coin.
    assert beta[0] > beta[1] > beta[2] > 0


def test_estimates_are_saved_with_the_artifact_and_averaged_over_an_ensemble(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    labels = flipped_linear_labels(rng, random_linear_reward(rng), 60, (0.0, 0.3))
    config = RMTrainConfig(batch_size=64, max_steps=6, eval_every=3, labeler_model="mistake")
    single = train_and_save(labels, tmp_path / "single", config)
    card = read_card(tmp_path / "single")
    assert card["labeler_model"] == single.labeler_estimates
    assert [row["labeler_id"] for row in card["labeler_model"]["labelers"]] == [0, 1]
    assert all(0 <= row["eps"] < 0.5 for row in card["labeler_model"]["labelers"])

    ensemble = train_ensemble(labels, 2, config)
    members = [m.labeler_estimates for m in ensemble.members]
    assert ensemble.labeler_estimates is not None and all(m is not None for m in members)
    for u, row in enumerate(ensemble.labeler_estimates["labelers"]):
        member_values = [
            m["labelers"][[r["labeler_id"] for r in m["labelers"]].index(u)]["eps"] for m in members
        ]
        assert row["eps"] == pytest.approx(float(np.mean(member_values)), abs=1e-7)
        assert row["labels"] == ensemble.members[0].data_summary["train_pairs"] // 2
    assert "val_labeler_loss" in ensemble.metrics

    plain = train_and_save(labels, tmp_path / "plain", dataclasses.replace(config, labeler_model="none"))
    assert plain.labeler_estimates is None and "labeler_model" not in read_card(tmp_path / "plain")
