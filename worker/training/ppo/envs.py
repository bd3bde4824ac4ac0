"""The vector-env contract PPO relies on (`sim.make`) and the reward-transform hook."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np


class VecEnv(Protocol):
    """What `sim.make(task, num_envs, seed)` returns.

    `step` takes actions `[N, act_dim]` in [-1, 1] and returns `(obs [N, obs_dim] float32,
    reward [N] float32, done [N] bool, info)`. `info` holds `success` (latched) and `truncated`
    `[N]` bool, `joint_pos [N, n_hands, 24]`, `hand_actions [N, n_hands, 20]`, `qpos [N, nq]`,
    `qvel [N, nv]`, all describing the state reached before auto-reset; obs rows of done envs are
    already the next episode's first observation.
    """

    num_envs: int
    obs_dim: int
    act_dim: int
    n_hands: int
    episode_length: int
    task_name: str

    def reset(self) -> np.ndarray: ...

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]: ...


EnvFactory = Callable[[str, int, int], VecEnv]
"""`(task, num_envs, seed) -> VecEnv`; `sim.make` by default."""

LogProbFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""`(obs [N, obs_dim], actions [N, act_dim]) -> log pi_theta(a|s) [N]` of the policy being trained."""


@runtime_checkable
class Resettable(Protocol):
    def reset(self, done: np.ndarray) -> None: ...


@runtime_checkable
class ReportsStats(Protocol):
    def stats(self) -> dict[str, float]:
        """The last call's terms (e.g. ``r_hf``, ``c``) as means over envs, for learning curves."""
        ...


RewardTransform = Callable[[np.ndarray, dict[str, Any], np.ndarray, np.ndarray, LogProbFn], np.ndarray]
"""Hook called once per env step before storage:
`(task_reward [N], info, obs [N, obs_dim], actions [N, act_dim], log_prob_fn) -> shaped reward [N]`.
`obs` is the observation the actions were taken in. If the object also has `reset(done [N] bool)`,
the trainer calls it after the step so per-env state (RM windows, running scales) can restart."""


def close_env(env: object) -> None:
    """Close an env that has `close()` (sim's thread pool); the contract does not require it."""
    close = getattr(env, "close", None)
    if callable(close):
        close()


def default_env_factory(task: str, num_envs: int, seed: int) -> VecEnv:
    """`sim.make`, imported at call time so this package imports before `sim` has tasks."""
    import sim

    return sim.make(task, num_envs=num_envs, seed=seed)


def backend_env_factory(backend: str, device: str) -> EnvFactory:
    """`sim.make` with a physics backend: `default_env_factory` for "mujoco", else MuJoCo Warp on ``device``."""
    if backend == "mujoco":
        return default_env_factory

    def make(task: str, num_envs: int, seed: int) -> VecEnv:
        import sim

        return sim.make(task, num_envs=num_envs, seed=seed, backend=backend, device=device)

    return make
