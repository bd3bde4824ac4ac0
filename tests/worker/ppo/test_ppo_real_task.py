"""PPO on real sim tasks (MuJoCo dual Shadow Hands), tiny budgets, seeded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sim
from worker.reports.diversity import diversity_report, load_joint_pos
from worker.training.ppo import Agent, PPOConfig, collect_trajectories, train_policy

pytestmark = pytest.mark.skipif(not hasattr(sim, "make"), reason="sim has no tasks yet")


@pytest.mark.slow
def test_tiny_budget_raises_task_reward_on_catch_over2underarm(tmp_path: Path) -> None:
    # 60 iterations x 32 envs x 16 steps = 30720 env steps; small nets, running normalisation.
    cfg = PPOConfig(
        task="CatchOver2Underarm",
        num_envs=32,
        rollout_steps=16,
        total_iterations=60,
        seed=0,
        actor_hidden=(64, 64),
        critic_hidden=(64, 64),
        normalize_obs=True,
        checkpoint_every=60,
        eval_episodes=0,
    )
    res = train_policy(cfg, tmp_path)
    reward = [m["task_reward"] for m in res.metrics]
    first, last = float(np.mean(reward[:10])), float(np.mean(reward[-10:]))
    # Mean task reward per env step, first 10 vs last 10 iterations (160 steps each, ~5 episodes, so
    # the episode phase averages out). Seen while sim was being tuned: +19 % to +43 % over seeds 0-2.
    assert last > 1.1 * first
    assert res.metrics[-1]["episode_return"] > res.metrics[10]["episode_return"]


def test_collect_on_handover_gives_sim_arrays_and_a_report(tmp_path: Path) -> None:
    env = sim.make("HandOver", num_envs=1, seed=0)
    agents = [Agent(env.obs_dim, env.act_dim, actor_hidden=(16,), critic_hidden=(16,)) for _ in range(2)]
    paths, ids = [], []
    for k, agent in enumerate(agents):
        rows = collect_trajectories(
            agent,
            "HandOver",
            tmp_path / f"p{k}",
            num_rollouts=2,
            deterministic=False,
            seed=k,
            metadata={"policy_id": k},
        )
        for r in rows:
            with np.load(r["path"]) as f:
                H = r["length"]
                assert 1 <= H <= env.episode_length
                assert f["joint_pos"].shape == (H, 2, 24) and f["actions"].shape == (H, 2, 20)
                assert f["qpos"].shape[0] == H and f["qvel"].shape[0] == H
                assert np.abs(f["joint_pos"]).max() <= 1.0 + 1e-6
            paths.append(r["path"])
            ids.append(k)
    report = diversity_report(load_joint_pos(paths), ids, png_path=tmp_path / "tsne.png", max_points=200)
    assert report["pairs"] == 4 and report["mean_pairwise_distance"] > 0.0
    assert (tmp_path / "tsne.png").is_file()
