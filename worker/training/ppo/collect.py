"""Checkpoint evaluation and trajectory collection (docs/ppo.md).

Both run N parallel envs and record the FIRST episode of each env, so every episode counts once and
short episodes are not over-represented. A trajectory ends at the env's reset (success, failure or
episode length), so lengths vary.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from worker.training.ppo.checkpoints import load_agent, write_eval
from worker.training.ppo.envs import EnvFactory, VecEnv, close_env, default_env_factory
from worker.training.ppo.networks import Agent

RECORDED_KEYS = ("joint_pos", "hand_actions", "qpos", "qvel")


def run_first_episodes(
    agent: Agent, env: VecEnv, deterministic: bool, seed: int, record: bool
) -> list[dict[str, np.ndarray]]:
    """One episode per env. Returns per env: `reward [H]`, `success [H]` and, with `record`,
    `joint_pos [H, n_hands, 24]`, `hand_actions [H, n_hands, 20]`, `qpos [H, nq]`, `qvel [H, nv]`.

    Step t's arrays describe the state reached by the t-th action (before any auto-reset). An env
    that never reports `done` within 2 * episode_length steps is cut there.
    """
    N = env.num_envs
    max_steps = 2 * int(env.episode_length) + 1
    gen = torch.Generator().manual_seed(seed)
    obs = env.reset()
    steps: list[dict[str, np.ndarray]] = []
    length = np.full(N, -1, dtype=np.int64)
    for t in range(max_steps):
        actions = agent.act(obs, deterministic=deterministic, generator=gen)
        obs, reward, done, info = env.step(actions)
        row = {"reward": np.asarray(reward, np.float32), "success": np.asarray(info["success"], bool)}
        if record:
            row.update({k: np.asarray(info[k]) for k in RECORDED_KEYS})
        steps.append(row)
        newly = (length < 0) & np.asarray(done, bool)
        length[newly] = t + 1
        if (length > 0).all():
            break
    length[length < 0] = len(steps)
    episodes = []
    for i in range(N):
        H = int(length[i])
        episodes.append({k: np.stack([steps[t][k][i] for t in range(H)]) for k in steps[0]})
    return episodes


@dataclass
class EvalResult:
    """Success over `episodes` first episodes; `kept` when success_rate >= threshold."""

    success_rate: float
    mean_return: float
    mean_length: float
    episodes: int
    threshold: float
    kept: bool
    deterministic: bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def evaluate_policy(
    agent: Agent,
    task: str,
    num_episodes: int,
    threshold: float,
    seed: int = 12345,
    deterministic: bool = True,
    env_factory: EnvFactory = default_env_factory,
) -> EvalResult:
    """Success rate over a fixed number of episodes (one per env, `num_episodes` envs)."""
    env = env_factory(task, num_episodes, seed)
    eps = run_first_episodes(agent, env, deterministic, seed, record=False)
    close_env(env)
    success = np.array([bool(e["success"][-1]) for e in eps])
    rate = float(success.mean())
    return EvalResult(
        success_rate=rate,
        mean_return=float(np.mean([e["reward"].sum() for e in eps])),
        mean_length=float(np.mean([len(e["reward"]) for e in eps])),
        episodes=num_episodes,
        threshold=threshold,
        kept=rate >= threshold,
        deterministic=deterministic,
    )


def evaluate_checkpoint(
    path: str | Path,
    num_episodes: int,
    threshold: float,
    seed: int = 12345,
    deterministic: bool = True,
    env_factory: EnvFactory = default_env_factory,
) -> EvalResult:
    """Evaluate a saved checkpoint and write its `eval.json`."""
    from worker.training.ppo.checkpoints import load_checkpoint

    ckpt = load_checkpoint(path, with_optimizer=False)
    ckpt.agent.eval()
    result = evaluate_policy(
        ckpt.agent, ckpt.config.task, num_episodes, threshold, seed, deterministic, env_factory
    )
    write_eval(path, result.to_dict())
    return result


def collect_trajectories(
    checkpoint: str | Path | Agent,
    task: str,
    out_dir: str | Path,
    num_rollouts: int = 5,
    deterministic: bool = True,
    seed: int = 0,
    metadata: Mapping[str, Any] | None = None,
    env_factory: EnvFactory = default_env_factory,
) -> list[dict[str, Any]]:
    """Roll out `num_rollouts` episodes and save each as `.npz`; return one metadata dict per rollout.

    npz arrays: `joint_pos [H, n_hands, 24]` (scaled to [-1, 1] by sim), `actions [H, n_hands, 20]`
    (finger actions), `qpos [H, nq]`, `qvel [H, nv]`, `reward [H]`, `success [H]`. The dicts carry
    `path, task, seed, rollout, length, success, return, deterministic` plus `metadata` (policy id,
    checkpoint id, ...), ready for trajectory rows.
    """
    agent = checkpoint if isinstance(checkpoint, Agent) else load_agent(checkpoint)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env = env_factory(task, num_rollouts, seed)
    episodes = run_first_episodes(agent, env, deterministic, seed, record=True)
    close_env(env)
    rows: list[dict[str, Any]] = []
    for k, ep in enumerate(episodes):
        path = out / f"{task}_seed{seed}_rollout{k}.npz"
        np.savez_compressed(
            path,
            joint_pos=ep["joint_pos"].astype(np.float32),
            actions=ep["hand_actions"].astype(np.float32),
            qpos=ep["qpos"].astype(np.float64),
            qvel=ep["qvel"].astype(np.float64),
            reward=ep["reward"].astype(np.float32),
            success=ep["success"].astype(bool),
        )
        rows.append(
            {
                **(metadata or {}),
                "path": str(path),
                "task": task,
                "seed": seed,
                "rollout": k,
                "length": int(len(ep["reward"])),
                "success": bool(ep["success"][-1]),
                "return": float(ep["reward"].sum()),
                "deterministic": deterministic,
            }
        )
    return rows
