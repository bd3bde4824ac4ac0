"""Gymnasium faces of the tasks: `DexPrefsEnv` (a `gymnasium.Env`) and `DexPrefsVectorEnv`.

Both wrap `sim.vec.VecEnv`. The single env does not auto-reset (Gymnasium's contract: call
``reset`` after ``terminated or truncated``); the vector env auto-resets in the same step
(``AutoresetMode.SAME_STEP``) and puts the last observation of finished episodes in
``infos["final_obs"]`` with the mask ``infos["_final_obs"]``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from sim.registry import make
from sim.tasks.observations import OBS_CLIP


def _spaces(obs_dim: int, act_dim: int) -> tuple[spaces.Box, spaces.Box]:
    obs = spaces.Box(-OBS_CLIP, OBS_CLIP, (obs_dim,), np.float32)
    act = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    return obs, act


class DexPrefsEnv(gym.Env[NDArray[Any], NDArray[Any]]):
    """One environment of a DexPrefs task (``gymnasium.make("DexPrefs/<Task>-v0")``)."""

    metadata: dict[str, Any] = {"render_modes": [], "render_fps": 60}

    def __init__(self, task: str, render_mode: str | None = None) -> None:
        self._vec = make(task, num_envs=1, seed=0, nthread=1, autoreset=False)
        self.task_name = task
        self.render_mode = render_mode
        self.observation_space, self.action_space = _spaces(self._vec.obs_dim, self._vec.act_dim)

    @property
    def model(self) -> Any:
        return self._vec.model

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[Any], dict[str, Any]]:
        super().reset(seed=seed)
        obs = self._vec.reset(seed=seed)
        return obs[0], {}

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        obs, reward, done, info = self._vec.step(np.asarray(action)[None])
        truncated = bool(info["truncated"][0])
        terminated = bool(done[0]) and not truncated
        out = {k: info[k][0] for k in ("success", "joint_pos", "hand_actions", "qpos", "qvel")}
        return obs[0], float(reward[0]), terminated, truncated, out

    def close(self) -> None:
        self._vec.close()


class DexPrefsVectorEnv(VectorEnv[NDArray[Any], NDArray[Any], NDArray[Any]]):
    """``num_envs`` environments stepped in parallel threads (``gymnasium.make_vec``)."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self, task: str, num_envs: int = 1, seed: int = 0, nthread: int | None = None, **_: Any
    ) -> None:
        self._vec = make(task, num_envs=num_envs, seed=seed, nthread=nthread)
        self.num_envs = num_envs
        self.task_name = task
        self.single_observation_space, self.single_action_space = _spaces(
            self._vec.obs_dim, self._vec.act_dim
        )
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[Any], dict[str, Any]]:
        if isinstance(seed, list):
            seed = seed[0]
        return self._vec.reset(seed=seed), {}

    def step(
        self, actions: NDArray[np.float32]
    ) -> tuple[
        NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]
    ]:
        obs, reward, done, info = self._vec.step(actions)
        truncated = info["truncated"]
        infos: dict[str, Any] = {k: info[k] for k in ("success", "joint_pos", "hand_actions", "qpos", "qvel")}
        if done.any():
            infos["final_obs"] = info["final_obs"]
            infos["_final_obs"] = done.copy()
        return obs, reward, done & ~truncated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        self._vec.close()
