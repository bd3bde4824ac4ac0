"""Gymnasium faces of the tasks: `DexPrefsEnv` (a `gymnasium.Env`) and `DexPrefsVectorEnv`.

Both wrap `sim.vec.VecEnv`. The single env does not auto-reset (Gymnasium's contract: call
``reset`` after ``terminated or truncated``); the vector env auto-resets in the same step
(``AutoresetMode.SAME_STEP``) and puts the last observation of finished episodes in
``infos["final_obs"]`` with the mask ``infos["_final_obs"]``.

With ``render_mode="rgb_array"``, ``render()`` returns the current state as an RGB frame
``[height, width, 3]`` uint8 (the vector env: a tuple of one frame per env), drawn off-screen
with the task's camera preset, the one its videos use. The camera is fitted to the pose of the
first frame rendered and then stays, so the view does not move within or between episodes.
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

RENDER_MODES = ["rgb_array"]
"""What ``render_mode`` accepts besides None."""


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")


class _FrameSource:
    """Off-screen frames of rows of a `VecEnv`, with the task's camera preset fitted once.

    The renderer (and its GL context) is made on the first frame, so an env that never renders
    needs no GL.
    """

    def __init__(self, task: str, width: int, height: int) -> None:
        self.task = task
        self.width, self.height = width, height
        self._renderer: Any = None

    def frame(self, qpos: NDArray[np.float64], model: Any) -> NDArray[np.uint8]:
        """RGB ``[height, width, 3]`` uint8 of one environment's ``qpos [nq]``."""
        if self._renderer is None:
            from sim.cameras import RenderConfig, camera_for_task
            from sim.render import Renderer

            config = RenderConfig(width=self.width, height=self.height)
            self._renderer = Renderer(model, config, camera=camera_for_task(self.task))
            self._renderer.fit(qpos)
        return self._renderer.render_qpos(qpos)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _spaces(obs_dim: int, act_dim: int) -> tuple[spaces.Box, spaces.Box]:
    obs = spaces.Box(-OBS_CLIP, OBS_CLIP, (obs_dim,), np.float32)
    act = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    return obs, act


class DexPrefsEnv(gym.Env[NDArray[Any], NDArray[Any]]):
    """One environment of a DexPrefs task (``gymnasium.make("DexPrefs/<Task>-v0")``)."""

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 60}

    def __init__(
        self, task: str, render_mode: str | None = None, width: int = 640, height: int = 480
    ) -> None:
        _check_render_mode(render_mode)
        self._vec = make(task, num_envs=1, seed=0, nthread=1, autoreset=False)
        self.task_name = task
        self.render_mode = render_mode
        self._frames = _FrameSource(task, width, height)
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

    def render(self) -> NDArray[np.uint8] | None:
        """The current state as an RGB frame with ``render_mode="rgb_array"``; else None."""
        if self.render_mode is None:
            gym.logger.warn(
                f"{self.task_name}: render() without a render_mode; make the env with "
                'render_mode="rgb_array" to get frames'
            )
            return None
        return self._frames.frame(self._vec.state.qpos[0], self._vec.model)

    def close(self) -> None:
        self._frames.close()
        self._vec.close()


class DexPrefsVectorEnv(VectorEnv[NDArray[Any], NDArray[Any], NDArray[Any]]):
    """``num_envs`` environments stepped in parallel threads (``gymnasium.make_vec``)."""

    metadata: dict[str, Any] = {
        "autoreset_mode": AutoresetMode.SAME_STEP,
        "render_modes": RENDER_MODES,
        "render_fps": 60,
    }

    def __init__(
        self,
        task: str,
        num_envs: int = 1,
        seed: int = 0,
        nthread: int | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        **_: Any,
    ) -> None:
        _check_render_mode(render_mode)
        self._vec = make(task, num_envs=num_envs, seed=seed, nthread=nthread)
        self.num_envs = num_envs
        self.task_name = task
        self.render_mode = render_mode
        self._frames = _FrameSource(task, width, height)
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

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """One RGB frame per env (the state each env is in now) with ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn(f"{self.task_name}: render() without a render_mode")
            return None
        qpos = self._vec.state.qpos
        return tuple(self._frames.frame(qpos[i], self._vec.model) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        self._frames.close()
        self._vec.close()
