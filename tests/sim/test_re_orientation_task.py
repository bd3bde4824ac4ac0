"""ReOrientation: the reward and goal rules against hand-computed cases, the two fixed hands, two
cubes and the 422-column layout, a cube turned to its goal counted as a goal reached (bonus, new
goals, the episode going on, the success latched), the drop reset, and a torque turning a cube in
the palm towards its goal raising the reward until the goal is reached."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

import sim
from sim import rewards
from sim import rotations as R
from sim.tasks.shadow_hand import RE_ORIENTATION_MARKER_OFFSET, ReOrientation
from sim.vec import VecEnv

a = np.array
Z = a([0.0, 0.0, 1.0])
ZERO = np.zeros((1, 40))


def _task(env: VecEnv) -> ReOrientation:
    assert isinstance(env.task, ReOrientation)
    return env.task


def test_re_orientation_reward_hand_cases() -> None:
    # -10 (0.02 + 0.03) + 1/(0.9 + 0.1) + 1/(1.9 + 0.1) = -0.5 + 1 + 0.5
    none = np.zeros((1, 40))
    assert rewards.re_orientation_reward(a(0.02), a(0.9), a(0.03), a(1.9), none)[0] == pytest.approx(1.0)
    # all 40 actions at 1: penalty 0.0002 * 40
    ones = np.ones((1, 40))
    assert rewards.re_orientation_reward(a(0.02), a(0.9), a(0.03), a(1.9), ones)[0] == pytest.approx(0.992)
    # cube 1 at its goal orientation (rot 0.05): + 1/0.15 and the 500 bonus; likewise for cube 2
    expected = -0.5 + 1 / 0.15 + 0.5 + 500.0
    assert rewards.re_orientation_reward(a(0.02), a(0.05), a(0.03), a(1.9), none)[0] == pytest.approx(
        expected
    )
    assert rewards.re_orientation_reward(a(0.03), a(1.9), a(0.02), a(0.05), none)[0] == pytest.approx(
        expected
    )
    # both at once: one bonus
    both = -10 * 0.05 + 2 / 0.15 + 500.0
    assert rewards.re_orientation_reward(a(0.02), a(0.05), a(0.03), a(0.05), none)[0] == pytest.approx(both)
    # the goal rule is strict at 0.1, either cube counts
    reached = rewards.re_orientation_goal_reached(a([0.05, 0.1, 0.2, 3.0]), a([3.0, 3.0, 0.0999, 0.1]))
    np.testing.assert_array_equal(reached, [1, 0, 1, 0])
    np.testing.assert_array_equal(
        rewards.re_orientation_reset(a([0.1, 0.5, 0.5, 0.2]), a([0.5, 0.19, 0.5, 0.5])), [1, 1, 0, 1]
    )


def test_re_orientation_scene_layout_and_observations() -> None:
    env = sim.make("ReOrientation", num_envs=1, seed=0, autoreset=False)
    task, m = _task(env), env.model
    assert (env.obs_dim, env.act_dim, env.episode_length, env.n_hands) == (422, 40, 600, 2)
    assert all(q is None for q in task.base_qadr) and m.nu == 40, "both bases fixed, as HandOver"
    assert [o.kind for o in task.config.objects] == ["cube", "cube"]
    np.testing.assert_allclose(env.state.goal_pos[0], [[0.0, -0.39, 0.56], [0.0, -0.76, 0.56]])
    for k in range(2):  # the markers float 0.12 m above the targets, in the goals' orientations
        g = task.goal_qadr[k]
        np.testing.assert_allclose(
            env.state.qpos[0, g : g + 3], env.state.goal_pos[0, k] + RE_ORIENTATION_MARKER_OFFSET
        )
        np.testing.assert_allclose(env.state.qpos[0, g + 3 : g + 7], env.state.goal_quat[0, k])
    pos, _ = task.object_pose(env.state.qpos)
    np.testing.assert_allclose(pos[0], [[0.0, -0.39, 0.6], [0.0, -0.76, 0.6]], atol=0.011)
    obs, _, _, _ = env.step(ZERO)
    pos, quat = task.object_pose(env.state.qpos)
    for k, start in enumerate((374, 398)):
        np.testing.assert_allclose(
            obs[0, start : start + 7], [*pos[0, k], *quat[0, k, 1:], quat[0, k, 0]], atol=1e-6
        )
        g = env.state.goal_quat[0, k]
        goal = [*env.state.goal_pos[0, k], *g[1:], g[0]]
        np.testing.assert_allclose(obs[0, start + 13 : start + 20], goal, atol=1e-6)
    # the cubes drop into the palms and stay there at zero action
    for _ in range(99):
        _, _, done, info = env.step(ZERO)
        assert not done[0]
    pos, _ = task.object_pose(info["qpos"])
    assert np.all(np.linalg.norm(pos[0] - env.state.goal_pos[0], axis=-1) < 0.06), pos
    env.close()


@pytest.mark.parametrize("k", [0, 1])
def test_a_cube_at_its_goal_reaches_it_and_new_goals_are_drawn(k: int) -> None:
    env = sim.make("ReOrientation", num_envs=1, seed=3, autoreset=False)
    task = _task(env)
    for _ in range(30):
        env.step(ZERO)
    old_goals = env.state.goal_quat[0].copy()
    qpos = env.state.qpos[0].copy()
    o = task.obj_qadr[k]
    qpos[o + 3 : o + 7] = old_goals[k]
    env.set_state([0], qpos)
    res = task.evaluate(env.state)
    d, rot, _, _ = task.goal_errors(env.state)
    assert rot[0, k] < 1e-6 and rot[0, 1 - k] > 0.1
    assert res.success[0] and res.goal_reached[0] and not res.terminated[0]
    expected = rewards.re_orientation_reward(d[:, 0], rot[:, 0], d[:, 1], rot[:, 1], env.state.actions)[0]
    assert res.reward[0] == pytest.approx(expected) and res.reward[0] > 500.0
    _, reward, done, info = env.step(ZERO)
    assert info["step_success"][0] and info["success"][0] and not done[0] and reward[0] > 500.0
    for j in range(2):  # both goals are redrawn, the markers with them
        assert not np.allclose(env.state.goal_quat[0, j], old_goals[j]), j
        g = task.goal_qadr[j]
        np.testing.assert_allclose(env.state.qpos[0, g + 3 : g + 7], env.state.goal_quat[0, j])
    _, reward, _, info = env.step(ZERO)
    assert not info["step_success"][0] and info["success"][0] and reward[0] < 500.0, "latched"
    env.close()


@pytest.mark.parametrize("k", [0, 1])
def test_a_dropped_cube_resets(k: int) -> None:
    env = sim.make("ReOrientation", num_envs=2, seed=2)
    task = _task(env)
    qpos = env.state.qpos.copy()
    o = task.obj_qadr[k]
    qpos[0, o : o + 3] = [0.3, -0.5, 0.1]  # on the floor beside the hands
    env.set_state([0, 1], qpos)
    assert task.evaluate(env.state).terminated.tolist() == [True, False]
    _, _, done, info = env.step(np.zeros((2, 40)))
    assert done.tolist() == [True, False] and not info["truncated"][0] and not info["success"][0]
    assert env.state.progress.tolist() == [0, 1]
    pos, _ = task.object_pose(env.state.qpos)
    assert np.linalg.norm(pos[0, k] - np.asarray(task.config.objects[k].pos)) < 0.02, "back at its start"
    env.close()


def _turning_torque(goal: np.ndarray, quat: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """A PD torque (world frame, N·m) turning a cube at ``quat`` with world angular velocity ``omega``
    towards ``goal``: 0.3 N·m/rad along the error's rotation vector, at most 0.08 N·m, damped."""
    err = R.quat_mul(goal, R.quat_conj(quat))
    v = err[1:] * np.sign(err[0])
    n = float(np.linalg.norm(v))
    rotvec = 2.0 * math.atan2(n, abs(err[0])) * v / max(n, 1e-12)
    tau = 0.3 * rotvec
    tau *= min(1.0, 0.08 / max(float(np.linalg.norm(tau)), 1e-12))
    return tau - 0.001 * omega


def test_a_torque_turning_a_cube_to_its_goal_raises_the_reward_and_reaches_it() -> None:
    """Cube 0 settles in hand 0's palm; its goal is set to its own orientation turned 0.8 rad about
    the vertical. A PD torque on the cube (``xfrc_applied``, `_turning_torque`) turns it in the cupped
    palm: ``rot`` falls, the reward rises, and the goal is reached (rot < 0.1) with the cube still in
    the palm."""
    env = sim.make("ReOrientation", num_envs=1, seed=0, autoreset=False)
    task, m = _task(env), env.model
    for _ in range(30):
        env.step(ZERO)
    _, quat = task.object_pose(env.state.qpos)
    env.state.goal_quat[0, 0] = R.quat_mul(R.quat_from_angle_axis(0.8, Z), quat[0, 0])
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = env.state.qpos[0], env.state.qvel[0]
    d.ctrl[:] = task.actions_to_ctrl(ZERO)[0]
    cube = m.body("object0").id
    o, ov = task.obj_qadr[0], int(m.jnt_dofadr[m.joint("object0:joint").id])
    rewards_seen, rots = [], []
    for _ in range(240):
        mujoco.mj_forward(m, d)
        d.xfrc_applied[cube, 3:] = _turning_torque(
            env.state.goal_quat[0, 0],
            d.qpos[o + 3 : o + 7],
            d.xmat[cube].reshape(3, 3) @ d.qvel[ov + 3 : ov + 6],
        )
        for _ in range(task.config.substeps):
            mujoco.mj_step(m, d)
        env.set_state([0], d.qpos.copy(), d.qvel.copy())
        res = task.evaluate(env.state)
        assert not res.terminated[0]
        rewards_seen.append(float(res.reward[0]))
        rots.append(float(task.goal_errors(env.state)[1][0, 0]))
        if res.goal_reached[0]:
            break
    assert res.goal_reached[0] and res.success[0], rots[-1]
    assert rots[0] > 0.4 and rots[-1] < rewards.RE_ORIENTATION_GOAL_ROT
    assert rewards_seen[-1] > rewards_seen[0] + 500.0
    before_bonus = rewards_seen[-1] - rewards.RE_ORIENTATION_BONUS
    assert before_bonus > rewards_seen[0] + 2.0, (rewards_seen[0], before_bonus)
    d_goal = task.goal_errors(env.state)[0]
    assert d_goal[0, 0] < 0.06, "the cube stays in the palm"
    env.close()
