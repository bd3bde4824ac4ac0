import json
from pathlib import Path

import numpy as np
import pytest
import torch

from worker.training.rm.ensemble import RewardEnsemble
from worker.training.rm.export import (
    load_reward_model,
    load_torchscript,
    read_card,
    save_reward_model,
    train_and_save,
)
from worker.training.rm.model import RewardModel, step_rewards
from worker.training.rm.synthetic import jerk_labels, smooth_trajectory
from worker.training.rm.trainer import RMTrainConfig, train_reward_model

pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")


def test_torchscript_output_equals_eager_and_files_describe_the_model(tmp_path: Path) -> None:
    labels = jerk_labels(np.random.default_rng(2), 20, lengths=(20, 30))
    cfg = RMTrainConfig(batch_size=32, max_steps=10, eval_every=5, val_fraction=0.3)
    res = train_reward_model(labels, cfg)
    art = save_reward_model(
        res.model,
        tmp_path / "rm-7",
        train_config=cfg,
        metrics=res.metrics,
        data_summary=res.data_summary,
        history=res.history,
        parent="rm-6",
    )
    x = torch.rand(257, 352) * 2 - 1
    scripted = torch.jit.load(str(art.torchscript))
    with torch.no_grad():
        eager = res.model(x)
        torch.testing.assert_close(scripted(x), eager, rtol=0, atol=1e-6)
        torch.testing.assert_close(scripted(x.reshape(257, 1, 352)), eager.reshape(257, 1), rtol=0, atol=1e-6)
        torch.testing.assert_close(load_reward_model(art.directory)(x), eager, rtol=0, atol=0)
        torch.testing.assert_close(load_torchscript(art.directory)(x), eager, rtol=0, atol=1e-6)
    assert scripted.window == 8 and scripted.input_dim == 352

    traj = smooth_trajectory(np.random.default_rng(0), 30, 2)
    torch.testing.assert_close(
        step_rewards(scripted, traj.joint_pos, traj.actions),
        step_rewards(res.model, traj.joint_pos, traj.actions),
        rtol=0,
        atol=1e-6,
    )

    config = json.loads(art.config.read_text())
    assert config["model"]["hidden"] == [512, 512, 512, 128, 32] and config["model"]["input_dim"] == 352
    assert config["ensemble_size"] is None
    assert RMTrainConfig.from_dict(config["train"]) == cfg
    card = read_card(art.directory)
    assert card["parent"] == "rm-6"
    assert card["data_summary"]["labels"] == 20 and card["data_summary"]["windows"] > 0
    assert card["metrics"]["steps"] == 10 and len(card["history"]) == len(res.history)


def test_ensemble_round_trip(tmp_path: Path) -> None:
    ens = RewardEnsemble([RewardModel(), RewardModel(), RewardModel()]).eval()
    art = save_reward_model(ens, tmp_path / "ens")
    x = torch.rand(16, 2, 352)
    loaded = load_reward_model(art.directory)
    assert isinstance(loaded, RewardEnsemble) and len(loaded) == 3
    scripted = torch.jit.load(str(art.torchscript))
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), ens(x), rtol=0, atol=0)
        torch.testing.assert_close(scripted(x), ens(x), rtol=0, atol=1e-6)
        torch.testing.assert_close(scripted.member_scores(x), ens.member_scores(x), rtol=0, atol=1e-6)


def test_train_and_save_warm_starts_from_the_parent_directory(tmp_path: Path) -> None:
    labels = jerk_labels(np.random.default_rng(4), 16, lengths=(20, 30))
    cfg = RMTrainConfig(batch_size=32, max_steps=4, eval_every=2, val_fraction=0.3)
    calls: list[tuple[int, int]] = []
    first = train_and_save(labels, tmp_path / "rm-1", cfg, progress=lambda c, t: calls.append((c, t)))
    assert calls[-1] == (4, 4) and read_card(first.artifact.directory)["parent"] is None
    zero = RMTrainConfig(max_steps=0, val_fraction=0.3)
    second = train_and_save(labels, tmp_path / "rm-2", zero, parent_dir=tmp_path / "rm-1", parent_id="rm-1")
    assert read_card(second.artifact.directory)["parent"] == "rm-1"
    x = torch.rand(8, 352)
    with torch.no_grad():
        torch.testing.assert_close(
            load_reward_model(tmp_path / "rm-2")(x), load_reward_model(tmp_path / "rm-1")(x)
        )
    ens = train_and_save(labels, tmp_path / "ens", zero, parent_dir=tmp_path / "rm-1", ensemble_size=2)
    loaded = load_reward_model(ens.artifact.directory)
    assert isinstance(loaded, RewardEnsemble) and len(loaded) == 2
    assert ens.metrics["members"] == 2 and ens.data_summary["labels"] == 16
