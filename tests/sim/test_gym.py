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
    env = gym.make(sim.gym_id(task), render_mode="rgb_array", width=64, height=48)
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
        frame = env.render()  # through the task's camera preset
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
        assert frame.std() > 10, f"{task}: a blank frame"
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


@pytest.mark.parametrize("task", ["HandOver", "CatchUnderarm"])
def test_rgb_array_frames_follow_the_state_through_the_task_camera(task: str) -> None:
    env = gym.make(sim.gym_id(task), render_mode="rgb_array", width=160, height=120)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)  # with the render check this time
        assert not [str(w.message) for w in caught if "gymnasium" in w.filename]
        env.reset(seed=5)
        first = env.render()
        assert first.shape == (120, 160, 3) and first.dtype == np.uint8
        assert first.std() > 10, "a real scene, not a blank frame"
        np.testing.assert_array_equal(env.render(), first)  # same state, same frame
        for _ in range(20):
            env.step(env.action_space.sample())
        moved = env.render()
        assert np.abs(moved.astype(int) - first.astype(int)).mean() > 0.5, "the frame follows the state"
    finally:
        env.close()


def test_render_without_a_render_mode_warns_and_returns_none_and_a_bad_mode_is_refused() -> None:
    env = gym.make(sim.gym_id("HandOver"))
    try:
        env.reset(seed=0)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert env.unwrapped.render() is None
        assert any("render_mode" in str(w.message) for w in caught)
    finally:
        env.close()
    with pytest.raises(ValueError, match="render_mode"):
        sim.gym_env.DexPrefsEnv("HandOver", render_mode="human")


def test_the_vector_env_renders_one_frame_per_env() -> None:
    envs = gym.make_vec(
        sim.gym_id("HandOver"),
        num_envs=2,
        vectorization_mode="vector_entry_point",
        render_mode="rgb_array",
        width=96,
        height=64,
    )
    try:
        envs.reset(seed=2)
        frames = envs.render()
        assert len(frames) == 2 and all(f.shape == (64, 96, 3) for f in frames)
        assert not np.array_equal(frames[0], frames[1]), "two envs start from different random poses"
    finally:
        envs.close()
