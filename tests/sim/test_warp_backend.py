"""The MuJoCo Warp backend (`sim.make(..., backend="warp")`) against the C backend, on Warp's CPU device.

The first step builds MuJoCo Warp's kernels (1.5-4 min on 2 cold cores, cached in ~/.cache/warp
for later runs), so every test here shares one compiled model through the module fixture.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

import sim
from sim.vec import VecEnv
from sim.warp_physics import WarpBufferOverflow, WarpPhysics

pytestmark = pytest.mark.slow

N = 3


def _actions(steps: int, act_dim: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, N, act_dim))


@pytest.fixture(scope="module")
def warm_warp() -> Iterator[None]:
    """Build the kernels once (one HandOver control step), so the tests time their own work."""
    env = sim.make("HandOver", num_envs=N, seed=0, backend="warp", device="cpu")
    env.step(np.zeros((N, env.act_dim)))
    env.close()
    yield


def test_every_task_model_goes_on_the_device() -> None:
    for task in sim.list_tasks():
        model = sim.build_model(task)
        physics = WarpPhysics(model, 2, 2, device="cpu")
        assert physics.device.is_cpu, task


def test_handover_runs_beside_the_c_backend(warm_warp: None) -> None:
    """Same seed, same actions, ten steps: both backends side by side, free running.

    Warp steps in float32 and computes contacts with its own collision code, so trajectories part:
    resets are exact; over ten steps of random actions (3 envs, seeds 3, 4, 5) qpos stayed within
    0.028, 0.029 and 0.002 of C's, rewards (0.04-0.07 here) within 0.0014, and episodes ended together.
    """
    c_env = sim.make("HandOver", num_envs=N, seed=3, nthread=1)
    w_env = sim.make("HandOver", num_envs=N, seed=3, backend="warp", device="cpu")
    np.testing.assert_array_equal(c_env.reset(), w_env.reset())
    start = w_env.state.qpos.copy()
    for a in _actions(10, c_env.act_dim):
        obs_c, rew_c, done_c, info_c = c_env.step(a)
        obs_w, rew_w, done_w, info_w = w_env.step(a)
        assert np.abs(info_c["qpos"] - info_w["qpos"]).max() < 0.1
        np.testing.assert_allclose(rew_w, rew_c, atol=5e-3)
        np.testing.assert_array_equal(done_w, done_c)
        assert obs_w.dtype == np.float32 and obs_w.shape == obs_c.shape and np.isfinite(obs_w).all()
    assert np.abs(info_w["qpos"] - start).max() > 1e-2, "the hands moved"
    c_env.close()
    w_env.close()


def test_one_step_from_the_same_states_matches_the_c_backend(warm_warp: None) -> None:
    """Each step starts both backends from C's state; the gap is one step's alone.

    Measured here over 3 seeds x 10 steps (the largest gap over 3 envs per step): median 2e-5, from
    6e-8 when nothing touches to 1.1e-3 when a finger meets a finger or the egg (Warp's convex
    collision and float32 against C's float64; other action draws reached 2e-2); a 1e-6 nudge of
    C's own qpos moves it about 1e-5 in a step. The hand joints' actuator forces (the
    reward-engineering baseline's input): median 5e-7, at most 4e-4. Observations: median 7e-4,
    up to 0.5 in the columns that read contacts (10 x fingertip force-torque, fingertip and joint
    velocities) at those events; rewards: median 1e-7, at most 1.1e-5.
    """
    gaps, torque_gaps, obs_gaps, reward_gaps = [], [], [], []
    for seed in (3, 4, 5):
        c_env = sim.make("HandOver", num_envs=N, seed=seed, nthread=1)
        w_env = sim.make("HandOver", num_envs=N, seed=seed, backend="warp", device="cpu")
        for a in _actions(10, c_env.act_dim, seed=seed):
            w_env.set_state(list(range(N)), c_env.state.qpos.copy(), c_env.state.qvel.copy())
            _, reward_c, _, info_c = c_env.step(a)
            _, reward_w, _, info_w = w_env.step(a)
            gaps.append(np.abs(info_c["qpos"] - info_w["qpos"]).max())
            torque_gaps.append(np.abs(info_c["hand_torques"] - info_w["hand_torques"]).max())
            obs_gaps.append(np.abs(info_c["final_obs"] - info_w["final_obs"]).max())
            reward_gaps.append(np.abs(reward_c - reward_w).max())
        c_env.close()
        w_env.close()
    assert np.median(gaps) < 1e-4, gaps
    assert max(gaps) < 5e-2, gaps
    assert np.median(torque_gaps) < 1e-4 and max(torque_gaps) < 1e-1, torque_gaps
    assert np.median(obs_gaps) < 5e-3, obs_gaps
    assert max(reward_gaps) < 1e-3, reward_gaps


def test_same_seed_same_trajectory_and_reset_reseeds(warm_warp: None) -> None:
    one = sim.make("HandOver", num_envs=N, seed=5, backend="warp", device="cpu")
    two = sim.make("HandOver", num_envs=N, seed=5, backend="warp", device="cpu")
    for a in _actions(4, one.act_dim, seed=1):
        obs_one, rew_one, _, _ = one.step(a)
        obs_two, rew_two, _, _ = two.step(a)
        np.testing.assert_array_equal(obs_one, obs_two)
        np.testing.assert_array_equal(rew_one, rew_two)
    first = one.reset(seed=42)
    one.step(_actions(1, one.act_dim)[0])
    np.testing.assert_array_equal(one.reset(seed=42), first)
    one.close()
    two.close()


def test_a_reset_world_leaves_the_others_untouched(warm_warp: None) -> None:
    """Teleporting world 0 (a masked write into the device arrays) changes no other world."""
    moved = sim.make("HandOver", num_envs=N, seed=7, backend="warp", device="cpu")
    still = sim.make("HandOver", num_envs=N, seed=7, backend="warp", device="cpu")
    actions = _actions(4, moved.act_dim, seed=2)
    for a in actions[:2]:
        moved.step(a)
        still.step(a)
    egg = moved.task.obj_qadr[0]
    qpos = moved.state.qpos[0].copy()
    qpos[egg + 2] += 0.05
    moved.set_state([0], qpos)
    for a in actions[2:]:
        _, _, _, info_moved = moved.step(a)
        _, _, _, info_still = still.step(a)
    np.testing.assert_array_equal(info_moved["qpos"][1:], info_still["qpos"][1:])
    np.testing.assert_array_equal(info_moved["qvel"][1:], info_still["qvel"][1:])
    assert np.abs(info_moved["qpos"][0, egg + 2] - info_still["qpos"][0, egg + 2]) > 0.01
    moved.close()
    still.close()


def test_a_diverged_world_is_reset_and_reported_alone(warm_warp: None) -> None:
    env = sim.make("HandOver", num_envs=N, seed=8, backend="warp", device="cpu")
    calm = sim.make("HandOver", num_envs=N, seed=8, backend="warp", device="cpu")
    qvel = np.zeros((1, env.model.nv))
    qvel[0, :] = 1e18
    env.set_state([0], env.state.qpos[:1].copy(), qvel)
    a = np.zeros((N, env.act_dim))
    obs, _, done, info = env.step(a)
    _, _, _, info_calm = calm.step(a)
    assert info["unstable"].tolist() == [True, False, False]
    assert done[0] and not done[1:].any()
    assert np.isfinite(obs).all()
    np.testing.assert_array_equal(info["qpos"][1:], info_calm["qpos"][1:])
    # The next step runs from the fresh episode drawn for world 0.
    _, _, done, info = env.step(a)
    assert not info["unstable"].any() and np.isfinite(info["qpos"]).all()
    env.close()
    calm.close()


def test_too_small_a_constraint_buffer_is_an_error(warm_warp: None) -> None:
    env: VecEnv = sim.make(
        "HandOver", num_envs=N, seed=0, backend="warp", device="cpu", warp_buffers={"njmax": 8}
    )
    with pytest.raises(WarpBufferOverflow, match=r"NEFC.*njmax=8"):
        env.step(np.zeros((N, env.act_dim)))
    env.close()


def test_an_unknown_backend_or_device_is_refused() -> None:
    with pytest.raises(ValueError, match="backend must be"):
        sim.make("HandOver", backend="mjx-typo")
    with pytest.raises(RuntimeError, match="not available"):
        sim.make("HandOver", backend="warp", device="cuda:7")
