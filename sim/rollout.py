"""Scripted rollouts for demos: a smooth, seed-dependent random policy, one episode at a time."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim.registry import make


def smooth_policy(
    act_dim: int, n_steps: int, seed: int, base_dims: NDArray[np.int64] | None = None
) -> NDArray[np.float64]:
    """Open-loop actions ``[n_steps, act_dim]`` in [-1, 1]: per dimension a bias plus two sinusoids.

    Frequencies are 0.2-1.5 Hz at 60 Hz control, so hands move visibly but smoothly; base dimensions
    (``base_dims``) get a quarter of the amplitude so that free-base hands stay near their start.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    t = np.arange(n_steps)[:, None] / 60.0
    bias = rng.uniform(-0.5, 0.5, act_dim)
    amp = rng.uniform(0.2, 0.6, (2, act_dim))
    freq = rng.uniform(0.2, 1.5, (2, act_dim))
    phase = rng.uniform(0.0, 2.0 * np.pi, (2, act_dim))
    a = bias + sum(amp[k] * np.sin(2.0 * np.pi * freq[k] * t + phase[k]) for k in range(2))
    if base_dims is not None and len(base_dims):
        a[:, base_dims] *= 0.25
    return np.clip(a, -1.0, 1.0)


def scripted_rollout(task: str, seed: int, max_steps: int = 200) -> dict[str, NDArray[np.generic]]:
    """One episode of ``task`` under `smooth_policy` (it need not solve the task).

    Returns ``joint_pos [H, n_hands, 24]``, ``actions [H, n_hands, 20]``, ``qpos [H, nq]``,
    ``qvel [H, nv]``, ``reward [H]`` and ``success [H]``; ``H ≤ max_steps`` ends at the first reset.
    """
    env = make(task, num_envs=1, seed=seed, nthread=1)
    try:
        env.reset()
        plan = smooth_policy(env.act_dim, max_steps, seed, env.task.base_action_cols())
        out: dict[str, list[NDArray[np.generic]]] = {
            k: [] for k in ("joint_pos", "actions", "qpos", "qvel", "reward", "success")
        }
        for t in range(max_steps):
            _, reward, done, info = env.step(plan[t][None])
            out["joint_pos"].append(info["joint_pos"][0])
            out["actions"].append(info["hand_actions"][0])
            out["qpos"].append(info["qpos"][0])
            out["qvel"].append(info["qvel"][0])
            out["reward"].append(reward[0])
            out["success"].append(info["success"][0])
            if done[0]:
                break
        return {k: np.stack(v) for k, v in out.items()}
    finally:
        env.close()
