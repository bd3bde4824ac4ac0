import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from worker.training.rm.synthetic import jerk_labels
from worker.training.rm.trainer import (
    RMTrainConfig,
    evaluate,
    init_model,
    prepare_data,
    train_reward_model,
    validation_mask,
)
from worker.training.rm.windows import LabelledPair, build_window_dataset, to_preferences

SMALL = RMTrainConfig(batch_size=64, max_steps=30, eval_every=10, val_fraction=0.25, progress_every=10)


@pytest.fixture(scope="module")
def small_labels() -> list[LabelledPair]:
    return jerk_labels(np.random.default_rng(7), 40, lengths=(20, 40), tie_ratio=2.0)


def test_learns_lower_jerk_wins_to_90_percent_held_out() -> None:
    labels = jerk_labels(np.random.default_rng(0), 1000, lengths=(30, 80), tie_ratio=2.0)
    held_out = jerk_labels(np.random.default_rng(1), 200, lengths=(30, 80), tie_ratio=2.0, id_prefix="t")
    cfg = RMTrainConfig(batch_size=256, max_steps=300, eval_every=50, val_fraction=0.2)
    result = train_reward_model(labels, cfg)
    test = evaluate(result.model, build_window_dataset(to_preferences(held_out)))
    assert result.data_summary["not_sure_dropped"] > 0  # near ties answered not_sure, left out
    assert test["pair_accuracy"] >= 0.90, test
    assert result.metrics["val_pair_accuracy"] is not None and result.metrics["val_pair_accuracy"] >= 0.85
    assert test["loss"] < 0.6  # chance is log 2 = 0.693


def test_split_is_by_pair_and_stable_as_labels_accumulate() -> None:
    ids = [f"pair-{i}" for i in range(400)]
    mask = validation_mask(ids, 0.2, "salt")
    assert 50 < mask.sum() < 110  # about 20 %
    grown = validation_mask([*ids, *(f"new-{i}" for i in range(400))], 0.2, "salt")
    np.testing.assert_array_equal(grown[:400], mask)  # a validation pair stays one
    # several labels of one pair land on the same side
    dup = validation_mask(["x", "y", "x", "z", "y"], 0.5, "salt")
    assert dup[0] == dup[2] and dup[1] == dup[4]
    # a tiny set still gets one validation pair
    assert validation_mask(["only-a", "only-b"], 0.01, "salt").sum() == 1


def test_no_pair_in_both_splits(small_labels: list[LabelledPair]) -> None:
    relabelled = small_labels + [
        dataclasses.replace(lab, choice="a" if lab.choice == "b" else "b") for lab in small_labels[:20]
    ]  # a second labeler on half of the pairs
    data = prepare_data(relabelled, SMALL)
    assert data.val is not None
    train_ids, val_ids = set(data.train.pair_ids), set(data.val.pair_ids)
    assert train_ids and val_ids and not train_ids & val_ids
    assert train_ids | val_ids == {lab.pair_id for lab in relabelled if lab.choice != "not_sure"}
    # windows follow their pair
    assert data.train.num_windows + data.val.num_windows == data.summary["windows"]
    result = train_reward_model(relabelled, dataclasses.replace(SMALL, max_steps=1))
    assert set(result.val_pair_ids) == val_ids


def test_warm_start_continues_from_parent(small_labels: list[LabelledPair]) -> None:
    cfg = dataclasses.replace(SMALL, max_steps=60, early_stopping=False)
    parent = train_reward_model(small_labels, cfg)
    parent_state = {k: v.clone() for k, v in parent.model.state_dict().items()}
    data = prepare_data(small_labels, cfg)
    assert data.val is not None
    parent_train, parent_val = (
        evaluate(parent.model, data.train)["loss"],
        evaluate(parent.model, data.val)["loss"],
    )

    same = train_reward_model(small_labels, dataclasses.replace(cfg, max_steps=0), parent=parent.model)
    for k, v in same.model.state_dict().items():
        torch.testing.assert_close(v, parent_state[k], rtol=0, atol=0)

    child_cfg = dataclasses.replace(cfg, seed=5, max_steps=10, eval_every=5)
    child = train_reward_model(small_labels, child_cfg, parent=parent.model)
    fresh = train_reward_model(small_labels, child_cfg)
    assert child.history[0]["step"] == 0  # the parent is evaluated before the first step
    assert child.history[0]["val_loss"] == pytest.approx(parent_val, abs=1e-6)
    # training goes on from the parent's fit of the training pairs, not from chance
    assert parent_train < 0.6
    assert child.history[1]["train_loss"] < parent_train + 0.05
    assert evaluate(init_model(child_cfg), data.train)["loss"] > 0.68
    assert child.history[1]["train_loss"] < fresh.history[0]["train_loss"] - 0.1
    for k, v in parent.model.state_dict().items():  # the parent is not modified
        torch.testing.assert_close(v, parent_state[k], rtol=0, atol=0)


def test_early_stopping_restores_best_weights() -> None:
    rng = np.random.default_rng(3)
    noise = jerk_labels(rng, 40, lengths=(20, 40))
    noise = [
        dataclasses.replace(lab, choice=("a", "b")[int(rng.integers(2))]) for lab in noise
    ]  # random labels
    cfg = RMTrainConfig(batch_size=64, max_steps=400, eval_every=5, patience=3, val_fraction=0.3)
    result = train_reward_model(noise, cfg)
    assert result.metrics["stopped_early"] == 1 and result.metrics["steps"] < 400
    losses = [h["val_loss"] for h in result.history]
    best = int(np.argmin(losses))
    assert result.metrics["best_step"] == result.history[best]["step"]
    assert len(losses) - 1 - best == cfg.patience
    val = prepare_data(noise, cfg).val
    assert val is not None
    assert evaluate(result.model, val)["loss"] == pytest.approx(losses[best], abs=1e-6)


def test_progress_callback_and_step_budget(small_labels: list[LabelledPair]) -> None:
    calls: list[tuple[int, int]] = []
    result = train_reward_model(
        small_labels,
        dataclasses.replace(SMALL, early_stopping=False),
        progress=lambda c, t: calls.append((c, t)),
    )
    assert calls == [(10, 30), (20, 30), (30, 30)]
    assert result.metrics["steps"] == 30 and result.metrics["best_step"] == 30
    assert [h["step"] for h in result.history] == [10, 20, 30]  # no step-0 evaluation without a parent
    assert result.history[1]["lr"] == pytest.approx(1e-3)


def test_step_lr_halves_every_step_size(small_labels: list[LabelledPair]) -> None:
    cfg = dataclasses.replace(SMALL, max_steps=25, lr_step_size=10, eval_every=5, early_stopping=False)
    lrs = {h["step"]: h["lr"] for h in train_reward_model(small_labels, cfg).history}
    assert (
        lrs[5] == pytest.approx(1e-3) and lrs[10] == pytest.approx(5e-4) and lrs[20] == pytest.approx(2.5e-4)
    )


def test_same_seed_same_model(small_labels: list[LabelledPair]) -> None:
    a = train_reward_model(small_labels, SMALL).model.state_dict()
    b = train_reward_model(small_labels, SMALL).model.state_dict()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    c = init_model(dataclasses.replace(SMALL, seed=1)).state_dict()
    assert not torch.equal(a["net.0.weight"], c["net.0.weight"])


def test_soft_not_sure_is_trained_with_target_half(small_labels: list[LabelledPair]) -> None:
    cfg = dataclasses.replace(SMALL, not_sure="soft", max_steps=5)
    data = prepare_data(small_labels, cfg)
    n_not_sure = sum(lab.choice == "not_sure" for lab in small_labels)
    assert n_not_sure > 0 and data.summary["not_sure_dropped"] == 0
    assert (np.concatenate([data.train.pair_target, data.val.pair_target]) == 0.5).sum() == n_not_sure  # type: ignore[union-attr]
    assert train_reward_model(small_labels, cfg).metrics["steps"] == 5


def test_config_json_round_trip(tmp_path: Path) -> None:
    cfg = dataclasses.replace(SMALL, not_sure="soft", seed=9)
    cfg.save_json(tmp_path / "config.json")
    loaded = RMTrainConfig.from_dict(json.loads((tmp_path / "config.json").read_text()))
    assert loaded == cfg
    assert RMTrainConfig() == RMTrainConfig(lr=1e-3, batch_size=4096, lr_step_size=1000, lr_gamma=0.5)


class _Killed(Exception):
    pass


@pytest.mark.parametrize("labeler_model", ["none", "mistake"])
def test_resume_from_checkpoint_ends_as_an_uninterrupted_run(
    small_labels: list[LabelledPair], tmp_path: Path, labeler_model: str
) -> None:
    cfg = dataclasses.replace(
        SMALL, max_steps=40, checkpoint_every=10, patience=100, labeler_model=labeler_model
    )
    whole = train_reward_model(small_labels, cfg)

    def kill_at_20(cur: int, total: int) -> None:
        if cur >= 20:
            raise _Killed

    ckpt = tmp_path / "rm.ckpt"
    with pytest.raises(_Killed):
        train_reward_model(small_labels, cfg, progress=kill_at_20, checkpoint=ckpt)
    assert ckpt.exists() and torch.load(ckpt, weights_only=False)["step"] == 20
    if labeler_model == "none":  # a checkpoint written before the labeler fields existed resumes too
        state = torch.load(ckpt, weights_only=False)
        del state["config"]["labeler_model"], state["config"]["labeler_lr"]
        torch.save(state, ckpt)
    resumed = train_reward_model(small_labels, cfg, checkpoint=ckpt)
    assert [h["step"] for h in resumed.history] == [h["step"] for h in whole.history]
    assert resumed.metrics["val_loss"] == pytest.approx(whole.metrics["val_loss"], abs=1e-7)
    for k, v in whole.model.state_dict().items():
        torch.testing.assert_close(resumed.model.state_dict()[k], v, rtol=0, atol=0)
    assert resumed.labeler_estimates == whole.labeler_estimates
    assert (whole.labeler_estimates is None) == (labeler_model == "none")
    with pytest.raises(ValueError, match="another config"):
        train_reward_model(small_labels, dataclasses.replace(cfg, lr=0.5), checkpoint=ckpt)
