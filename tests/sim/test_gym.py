"""Gymnasium registration: every task passes `check_env`; the vector env follows SAME_STEP autoreset."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim.registry import TASKS


@pytest.mark.parametrize("task", list(TASKS))
def test_check_env(task: str) -> None:
    env = gym.make(sim.gym_id(task))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped, skip_render_check=True)
        assert not [str(w.message) for w in caught if "gymnasium" in w.filename]
        obs, info = env.reset(seed=3)
        assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(reward, float) and not terminated and not truncated
        assert info["joint_pos"].shape == (sim.make(task).n_hands, 24)
    finally:
        env.close()


def test_vector_env_autoresets_in_the_same_step() -> None:
    envs = gym.make_vec(sim.gym_id("HandOver"), num_envs=3, vectorization_mode="vector_entry_point")
    try:
        assert envs.num_envs == 3 and envs.single_action_space.shape == (40,)
        obs, _ = envs.reset(seed=1)
        assert obs.shape == (3, 398)
        zero = np.zeros((3, 40), dtype=np.float32)
        for _ in range(74):
            obs, reward, terminated, truncated, infos = envs.step(zero)
            assert not (terminated | truncated).any()
        obs, reward, terminated, truncated, infos = envs.step(zero)
        assert truncated.all() and not terminated.any()
        assert infos["_final_obs"].all() and infos["final_obs"].shape == (3, 398)
        assert not np.array_equal(obs, infos["final_obs"])
    finally:
        envs.close()
