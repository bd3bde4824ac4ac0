"""SwingCup: the reward and success formulas against hand-computed cases, the cup and the 417-column
layout, turned cups counted by the success rule, the off-table reset, and a scripted approach and
turn (hands to the handles, then a torque on the cup) moving the reward and success the right way."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

import sim
from sim import rewards
from sim import rotations as R
from sim.tasks.swing_cup import SWING_CUP_GOAL_QUAT, SWING_CUP_QUAT, SwingCup
from sim.vec import VecEnv
from sim.vessels import CUP_HANDLE_POINT

a = np.array
Z = a([0.0, 0.0, 1.0])


def _task(env: VecEnv) -> SwingCup:
    assert isinstance(env.task, SwingCup)
    return env.task


def _turned(env: VecEnv, angle: float, z: float | None = None) -> np.ndarray:
    """Env 0's qpos with the cup turned ``angle`` about z from its start (and its frame at ``z``)."""
    task = _task(env)
    qpos = env.state.qpos[0].copy()
    a0 = task.root_qadr
    qpos[a0 + 3 : a0 + 7] = R.quat_mul(R.quat_from_angle_axis(angle, Z), a(SWING_CUP_QUAT))
    if z is not None:
        qpos[a0 + 2] = z
    env.set_state([0], qpos)
    return qpos


def test_swing_cup_reward_hand_cases() -> None:
    # At reset rot = π: the gated term is 5 / 3.2416 - 1 = 0.5425.
    assert rewards.swing_cup_reward(a(0.3), a(0.2), a(math.pi)) == pytest.approx(
        -0.5 + 5 / (math.pi + 0.1) - 1
    )
    # Turned to the goal (rot 0): 5 / 0.1 - 1 = 49; at the success bound 5 / 0.885 - 1 = 4.65.
    assert rewards.swing_cup_reward(a(0.1), a(0.1), a(0.0)) == pytest.approx(48.8)
    assert rewards.swing_cup_reward(a(0.0), a(0.0), a(0.785)) == pytest.approx(4.6497, abs=1e-4)
    # The gate is strict at fd 0.4 for either hand: only the distances count.
    assert rewards.swing_cup_reward(a(0.4), a(0.1), a(0.0)) == pytest.approx(-0.5)
    assert rewards.swing_cup_reward(a(0.1), a(0.4), a(0.0)) == pytest.approx(-0.5)
    rots = a([0.0, 0.78, 0.785, 0.79, math.pi])
    np.testing.assert_array_equal(rewards.swing_cup_success(rots), [1, 1, 0, 0, 0])
    np.testing.assert_array_equal(rewards.swing_cup_reset(a([0.2, 0.3, 0.31, 0.6])), [1, 1, 0, 0])
    # The fork's start (1.57 about z) is π (to 1e-3) from its goal (1.5π about z).
    assert R.rotation_distance(a(SWING_CUP_QUAT), SWING_CUP_GOAL_QUAT) == pytest.approx(math.pi, abs=2e-3)


def test_swing_cup_scene_layout_and_observations() -> None:
    env = sim.make("SwingCup", num_envs=1, seed=0, autoreset=False)
    task, m = _task(env), env.model
    assert (env.obs_dim, env.act_dim, env.episode_length) == (417, 52, 300)
    joint = m.joint("cup:joint")
    assert m.jnt_type[joint.id] == mujoco.mjtJoint.mjJNT_FREE
    cup_geoms = [g for g in range(m.ngeom) if m.geom(g).name.startswith("cup")]
    primitive = {mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_BOX}
    assert cup_geoms and {int(m.geom_type[g]) for g in cup_geoms} == {int(t) for t in primitive}
    np.testing.assert_allclose(m.geom_size[m.geom("table").id], [0.15, 0.15, 0.3])
    # handle 0 on +y (hand 0's side), handle 1 on -y, at the bars' centres
    hx, _, hz = CUP_HANDLE_POINT
    pts = task.points(env.state.sensordata)[0]
    np.testing.assert_allclose(pts, [[0.0, hx, 0.6 + hz], [0.0, -hx, 0.6 + hz]], atol=2e-3)
    res = task.evaluate(env.state)
    tips = task.fingertip_points(env.state.sensordata)
    fd = [rewards.fingertip_distance(tips[:, h], pts[None, h])[0] for h in range(2)]
    assert min(fd) > 0.4  # the hands start above, the gate closed
    assert res.reward[0] == pytest.approx(-sum(fd)) and not res.success[0] and not res.terminated[0]
    obs, _, done, _ = env.step(np.zeros((1, 52)))
    pos, quat = task.object_root_pose(env.state.qpos)
    np.testing.assert_allclose(obs[0, 398:405], [*pos[0], *quat[0, 1:], quat[0, 0]], atol=1e-6)
    np.testing.assert_allclose(obs[0, 411:417], task.points(env.state.sensordata)[0].ravel(), atol=1e-6)
    # the cup stands still on the table at zero action
    for _ in range(99):
        _, _, done, info = env.step(np.zeros((1, 52)))
        assert not done[0]
    pos, _ = task.object_root_pose(info["qpos"])
    np.testing.assert_allclose(pos[0], [0.0, 0.0, 0.6], atol=3e-3)
    assert task.cup_rotation(info["qpos"])[0] == pytest.approx(math.pi, abs=0.01)
    env.close()


TURNS = {0.0: False, 0.5 * math.pi: False, 0.7 * math.pi: False, 0.8 * math.pi: True, math.pi: True,
         -0.8 * math.pi: True, 1.2 * math.pi: True, 1.3 * math.pi: False}  # fmt: skip
"""Turn from the start (rad about z) → success: ``rot`` = the turn's distance from ±π, < 0.785."""


def test_a_turned_cup_counts_and_the_success_latches() -> None:
    env = sim.make("SwingCup", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    for turn, ok in TURNS.items():
        _turned(env, turn)
        rot = task.cup_rotation(env.state.qpos)[0]
        assert rot == pytest.approx(abs(math.pi - abs(turn) % (2 * math.pi)), abs=2e-3), turn
        res = task.evaluate(env.state)
        pts = task.points(env.state.sensordata)
        tips = task.fingertip_points(env.state.sensordata)
        fd = [rewards.fingertip_distance(tips[:, h], pts[:, h])[0] for h in range(2)]
        assert res.success[0] == ok, turn
        assert res.reward[0] == pytest.approx(rewards.swing_cup_reward(a(fd[0]), a(fd[1]), a(rot))), turn
    env.reset()
    _turned(env, math.pi)
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert info["step_success"][0] and info["success"][0]
    _turned(env, 0.0)
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert not info["step_success"][0] and info["success"][0], "latched for the episode"
    env.close()


def test_the_cup_off_the_table_resets() -> None:
    env = sim.make("SwingCup", num_envs=2, seed=0)
    task = _task(env)
    start = env.state.qpos[0].copy()
    _turned(env, 0.0, z=0.25)
    assert task.evaluate(env.state).terminated.tolist() == [True, False]
    _, _, done, info = env.step(np.zeros((2, 52)))
    assert done.tolist() == [True, False] and not info["truncated"][0]
    np.testing.assert_array_equal(env.state.qpos[0], start)
    env.close()


def _approach(
    task: SwingCup, tips0: np.ndarray, pts0: np.ndarray, step: int, lift: float = 0.0
) -> np.ndarray:
    """Both bases moved (ramped over 30 steps) so that each hand's mean fingertip goes to 0.045 m
    outside its handle point (``lift`` m higher)."""
    action = np.zeros(52)
    for h, s in ((0, 1.0), (1, -1.0)):
        target = pts0[h] + a([0.0, s * 0.045, lift])
        action[26 * h : 26 * h + 3] = np.clip(
            (target - tips0[h]) / task.base_reach * min(1.0, step / 30), -1, 1
        )
    return action


def test_scripted_approach_and_turn_raise_the_reward_and_succeed() -> None:
    """The hands come down beside the handles (both fd < 0.4: the turning term's gate opens), then,
    lifted 0.15 m clear, a torque of 0.3 N·m about z on the cup (``xfrc_applied``) turns it half a
    turn and success follows once rot < 0.785; at the approach's fingertip distances the turned
    cup's reward is higher than the approach's."""
    env = sim.make("SwingCup", num_envs=1, seed=0, autoreset=False)
    task, m = _task(env), env.model
    tips0 = task.fingertip_points(env.state.sensordata)[0].mean(axis=1)
    pts0 = task.points(env.state.sensordata)[0].copy()
    rs = []
    for step in range(60):
        _, r, done, info = env.step(_approach(task, tips0, pts0, step)[None])
        assert not done[0]
        rs.append(float(r[0]))
    fd = task.finger_distances(env.state, task.points(env.state.sensordata))[0]
    assert np.all(fd < rewards.SWING_CUP_GATE_FD), fd
    assert rs[-1] > rs[0] + 1.2, (rs[0], rs[-1])
    approached = rs[-1]
    # turn the cup with the hands lifted out of the way
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = env.state.qpos[0], env.state.qvel[0]
    d.ctrl[:] = task.actions_to_ctrl(_approach(task, tips0, pts0, 60, lift=0.15)[None])[0]
    cup = m.body("cup").id
    rots = []
    for step in range(200):
        d.xfrc_applied[cup, 5] = 0.3 if step >= 40 else 0.0
        for _ in range(task.config.substeps):
            mujoco.mj_step(m, d)
        env.set_state([0], d.qpos.copy(), d.qvel.copy())
        res = task.evaluate(env.state)
        assert not res.terminated[0], step
        rots.append(float(task.cup_rotation(env.state.qpos)[0]))
        if res.success[0]:
            break
    assert res.success[0], rots[-1]
    assert rots[-1] < rewards.SWING_CUP_SUCCESS_ROT < 2.0 < rots[40]
    pos, quat = task.object_root_pose(env.state.qpos)
    assert abs(pos[0, 2] - 0.6) < 0.03 and R.quat_rotate(quat[0], Z)[2] > 0.95, "upright on the table"
    # the same fingertip distances as at the end of the approach: the turned cup pays more
    turned = rewards.swing_cup_reward(fd[0], fd[1], a(rots[-1]))
    assert turned > approached + 2.0, (approached, turned)
    env.close()
