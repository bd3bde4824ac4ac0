from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from worker.training.ppo import (
    Agent,
    collect_trajectories,
    evaluate_checkpoint,
    evaluate_policy,
    kept_checkpoints,
)
from worker.training.ppo.checkpoints import save_checkpoint
from worker.training.ppo.config import PPOConfig


class GoalSeeker(Agent):
    """A hand-written perfect policy for the toy task: action = 10 * (goal - pos)."""

    def __init__(self) -> None:
        super().__init__(9, 4, actor_hidden=(4,), critic_hidden=(4,))
        self.actor = torch.nn.Sequential(torch.nn.Linear(9, 4))
        with torch.no_grad():
            w = torch.zeros(4, 9)
            w[:, :4] = -10.0 * torch.eye(4)
            w[:, 4:8] = 10.0 * torch.eye(4)
            self.actor[0].weight.copy_(w)
            self.actor[0].bias.zero_()


def test_collect_trajectories_writes_npz_and_rows(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    agent = Agent(9, 4, actor_hidden=(16,), critic_hidden=(16,))
    rows = collect_trajectories(
        agent,
        "toy",
        tmp_path,
        num_rollouts=5,
        deterministic=True,
        seed=3,
        metadata={"policy_id": 7, "checkpoint_id": 11},
        env_factory=toy_factory,
    )
    assert len(rows) == 5
    assert [r["rollout"] for r in rows] == [0, 1, 2, 3, 4]
    for r in rows:
        assert r["policy_id"] == 7 and r["checkpoint_id"] == 11 and r["task"] == "toy" and r["seed"] == 3
        assert r["length"] == 20
        with np.load(r["path"]) as f:
            assert f["joint_pos"].shape == (20, 2, 24) and f["joint_pos"].dtype == np.float32
            assert f["actions"].shape == (20, 2, 20)
            assert f["qpos"].shape == (20, 4) and f["qvel"].shape == (20, 4)
            assert f["reward"].shape == (20,) and f["success"].dtype == bool
            assert r["return"] == float(f["reward"].sum())
    json.dumps(rows)
    again = collect_trajectories(
        agent, "toy", tmp_path / "b", num_rollouts=5, deterministic=True, seed=3, env_factory=toy_factory
    )
    with np.load(rows[2]["path"]) as f, np.load(again[2]["path"]) as g:
        assert np.array_equal(f["qpos"], g["qpos"])


def test_sampled_rollouts_are_seeded(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    agent = Agent(9, 4, actor_hidden=(16,), critic_hidden=(16,))

    def run(seed: int, sub: str) -> np.ndarray:
        rows = collect_trajectories(
            agent,
            "toy",
            tmp_path / sub,
            num_rollouts=2,
            deterministic=False,
            seed=seed,
            env_factory=toy_factory,
        )
        with np.load(rows[0]["path"]) as f:
            return np.asarray(f["actions"])

    assert np.array_equal(run(1, "a"), run(1, "b"))
    assert not np.array_equal(run(1, "c"), run(2, "d"))


def test_evaluation_success_rate_and_keep_threshold(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    good = GoalSeeker()
    res = evaluate_policy(good, "toy", num_episodes=10, threshold=0.9, env_factory=toy_factory)
    assert res.success_rate == 1.0 and res.kept and res.episodes == 10 and res.mean_length == 20.0
    idle = Agent(9, 4, actor_hidden=(4,), critic_hidden=(4,))
    with torch.no_grad():
        for p in idle.actor.parameters():
            p.zero_()
    bad = evaluate_policy(idle, "toy", num_episodes=10, threshold=0.1, env_factory=toy_factory)
    assert bad.success_rate == 0.0 and not bad.kept

    cfg = PPOConfig(task="toy", num_envs=4, rollout_steps=4, actor_hidden=(4,), critic_hidden=(4,))
    path = save_checkpoint(tmp_path, 3, idle, cfg, {"global_step": 0, "lr": 3e-4})
    ev = evaluate_checkpoint(path, num_episodes=6, threshold=0.5, env_factory=toy_factory)
    assert ev.success_rate == 0.0 and not ev.kept
    assert json.loads((path / "eval.json").read_text())["kept"] is False
    assert kept_checkpoints(tmp_path) == []
    assert evaluate_checkpoint(path, num_episodes=6, threshold=0.0, env_factory=toy_factory).kept
    assert kept_checkpoints(tmp_path) == [path]
