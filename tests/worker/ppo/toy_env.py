"""A tiny vector env that follows the `sim.make` contract: two point masses reach their goals.

obs = [pos (2 x 2), goal (2 x 2), t / episode_length]  -> obs_dim 9; actions [N, 4] in [-1, 1] are
velocities. reward = -sum of both distances; success (latched) once both are within 0.15.
Episodes end by time-out only. Info arrays describe the state before the auto-reset.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class ToyReachEnv:
    n_hands = 2
    act_dim = 4
    obs_dim = 9

    def __init__(self, task: str, num_envs: int, seed: int, episode_length: int = 20) -> None:
        self.task_name = task
        self.num_envs = num_envs
        self.episode_length = episode_length
        self.rng = np.random.default_rng(seed)
        self.pos = np.zeros((num_envs, 4))
        self.goal = np.zeros((num_envs, 4))
        self.vel = np.zeros((num_envs, 4))
        self.t = np.zeros(num_envs, dtype=np.int64)
        self.success = np.zeros(num_envs, dtype=bool)

    def _reset_rows(self, rows: np.ndarray) -> None:
        n = int(rows.sum())
        self.pos[rows] = self.rng.uniform(-0.5, 0.5, (n, 4))
        self.goal[rows] = self.rng.uniform(-0.5, 0.5, (n, 4))
        self.vel[rows] = 0.0
        self.t[rows] = 0
        self.success[rows] = False

    def _obs(self) -> np.ndarray:
        frac = (self.t / self.episode_length)[:, None]
        return np.concatenate([self.pos, self.goal, frac], axis=1).astype(np.float32)

    def reset(self) -> np.ndarray:
        self._reset_rows(np.ones(self.num_envs, dtype=bool))
        return self._obs()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        assert a.shape == (self.num_envs, self.act_dim)
        self.vel = 0.1 * a
        self.pos = self.pos + self.vel
        self.t += 1
        dist = np.linalg.norm((self.pos - self.goal).reshape(-1, 2, 2), axis=-1)
        reward = -dist.sum(-1)
        step_success = (dist < 0.15).all(-1)
        self.success |= step_success
        truncated = self.t >= self.episode_length
        done = truncated.copy()
        joint_pos = np.zeros((self.num_envs, 2, 24), dtype=np.float32)
        joint_pos[:, :, :2] = np.clip(self.pos.reshape(-1, 2, 2), -1, 1)
        hand_actions = np.zeros((self.num_envs, 2, 20), dtype=np.float32)
        hand_actions[:, :, :2] = a.reshape(-1, 2, 2)
        info = {
            "success": self.success.copy(),
            "step_success": step_success,
            "truncated": truncated,
            "joint_pos": joint_pos,
            "hand_actions": hand_actions,
            "qpos": self.pos.astype(np.float32).copy(),
            "qvel": self.vel.astype(np.float32).copy(),
            "final_obs": self._obs(),
        }
        if done.any():
            self._reset_rows(done)
        return self._obs(), reward.astype(np.float32), done, info


def make_toy(task: str, num_envs: int, seed: int) -> ToyReachEnv:
    return ToyReachEnv(task, num_envs, seed)
