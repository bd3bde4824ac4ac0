"""Batched stepping: thread-count and batch-size invariance, exact replay from stored qpos/qvel."""

from __future__ import annotations

import mujoco
import numpy as np

import sim


def _trace(env: sim.vec.VecEnv, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[name-defined]
    rng = np.random.default_rng(seed)
    obs, rew = [], []
    for _ in range(steps):
        o, r, _, _ = env.step(rng.uniform(-1, 1, (env.num_envs, env.act_dim)))
        obs.append(o)
        rew.append(r)
    return np.stack(obs), np.stack(rew)


def test_results_do_not_depend_on_threads() -> None:
    one = sim.make("CatchUnderarm", num_envs=3, seed=7, nthread=1)
    two = sim.make("CatchUnderarm", num_envs=3, seed=7, nthread=2)
    o1, r1 = _trace(one, 20, 0)
    o2, r2 = _trace(two, 20, 0)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    one.close()
    two.close()


def test_env_i_does_not_depend_on_batch_size() -> None:
    small = sim.make("HandOver", num_envs=1, seed=9)
    big = sim.make("HandOver", num_envs=3, seed=9)
    np.testing.assert_array_equal(small.reset(), big.reset()[:1])
    small.close()
    big.close()


def test_step_is_two_mj_steps() -> None:
    """A control step is two mj_steps; info holds the state reached, exactly."""
    env = sim.make("CatchUnderarm", num_envs=1, seed=1)
    m = env.model
    d = mujoco.MjData(m)
    d.qpos[:] = env.state.qpos[0]
    mujoco.mj_forward(m, d)
    action = np.full((1, 52), 0.3)
    _, _, _, info = env.step(action)
    d.ctrl[:] = env.task.actions_to_ctrl(action)[0]
    mujoco.mj_step(m, d, 2)
    np.testing.assert_array_equal(info["qpos"][0], d.qpos)
    np.testing.assert_array_equal(info["qvel"][0], d.qvel)
    # Sensors come from the last substep's mj_step, i.e. they are evaluated one substep earlier.
    np.testing.assert_array_equal(env.state.sensordata[0], d.sensordata)
    # The info arrays are those of the state reached.
    np.testing.assert_allclose(env.task.joint_pos(info["qpos"]).astype(np.float32), info["joint_pos"])
    # The reward-engineering inputs: actuator force at each hand joint over the last substep (the
    # same evaluation as the sensors), and the joint velocities reached, for both hands.
    dofs = env.task.hand_dadr.ravel()
    assert info["hand_torques"].shape == info["hand_qvel"].shape == (1, 2 * 24)
    np.testing.assert_array_equal(info["hand_torques"][0], d.qfrc_actuator[dofs])
    np.testing.assert_array_equal(info["hand_qvel"][0], d.qvel[dofs])
    assert np.abs(info["hand_torques"]).max() > 1e-3  # the position actuators are pulling
    env.close()


def test_reset_reseeds() -> None:
    env = sim.make("TwoCatchUnderarm", num_envs=2, seed=0)
    a = env.reset(seed=42)
    env.step(np.zeros((2, 52)))
    b = env.reset(seed=42)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[0], a[1]), "envs draw different starts"
    env.close()
