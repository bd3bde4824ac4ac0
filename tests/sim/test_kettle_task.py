"""Kettle: the reward and success formulas against hand-computed cases, the kettle, the loose bucket
and the 417-column layout, a placed bucket under the spout counted by the success rule, the
off-table reset, and a scripted approach and pour (hands to the handle and the bucket, then a force
carrying the bucket under the spout) moving the reward and success the right way."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import sim
from sim import rewards
from sim.tasks.kettle import KETTLE_BUCKET_POS, Kettle
from sim.vec import VecEnv
from sim.vessels import BUCKET_MOUTH_HEIGHT

a = np.array


def _task(env: VecEnv) -> Kettle:
    assert isinstance(env.task, Kettle)
    return env.task


def _bucket_qadr(env: VecEnv) -> int:
    return int(env.model.jnt_qposadr[env.model.joint("bucket:joint").id])


def _placed(env: VecEnv, point: np.ndarray) -> np.ndarray:
    """Env 0's qpos with the (upright) bucket moved so that its point is at ``point``."""
    qpos = env.state.qpos[0].copy()
    b = _bucket_qadr(env)
    qpos[b : b + 3] = point - a([0.0, 0.0, BUCKET_MOUTH_HEIGHT])
    env.set_state([0], qpos)
    return qpos


def _reward_of(task: Kettle, env: VecEnv) -> float:
    pts = task.points(env.state.sensordata)
    fd = task.finger_distances(env.state, pts)[0]
    return float(rewards.kettle_reward(fd[0], fd[1], task.spout_distance(env.state.sensordata)[0]))


def test_kettle_reward_hand_cases() -> None:
    # At reset the spout is 0.122 m from the bucket point: with both hands on, 1 + 0.5 - 0.244 - fd.
    assert rewards.kettle_reward(a(0.3), a(0.2), a(0.122)) == pytest.approx(1 + 0.5 - 0.244 - 0.5)
    # Spout at the point: the gated term is its maximum 0.5; at the success bound 0.05 it is 0.4.
    assert rewards.kettle_reward(a(0.1), a(0.1), a(0.0)) == pytest.approx(1.3)
    assert rewards.kettle_reward(a(0.0), a(0.0), a(0.05)) == pytest.approx(1.4)
    # The gate is strict at fd 0.7 for either hand: only the distances count.
    assert rewards.kettle_reward(a(0.7), a(0.1), a(0.0)) == pytest.approx(0.2)
    assert rewards.kettle_reward(a(0.1), a(0.7), a(0.0)) == pytest.approx(0.2)
    # A far spout makes the gated term negative: 0.5 - 2 * 0.4 = -0.3.
    assert rewards.kettle_reward(a(0.0), a(0.0), a(0.4)) == pytest.approx(0.7)
    np.testing.assert_array_equal(rewards.kettle_success(a([0.0, 0.049, 0.05, 0.122])), [1, 1, 0, 0])
    np.testing.assert_array_equal(rewards.kettle_reset(a([0.05, 0.2, 0.21, 0.5])), [1, 1, 0, 0])


def test_kettle_scene_layout_and_observations() -> None:
    env = sim.make("Kettle", num_envs=1, seed=0, autoreset=False)
    task, m = _task(env), env.model
    assert (env.obs_dim, env.act_dim, env.episode_length) == (417, 52, 125)
    for joint in ("kettle:joint", "bucket:joint"):
        assert m.jnt_type[m.joint(joint).id] == mujoco.mjtJoint.mjJNT_FREE
    geoms = [g for g in range(m.ngeom) if m.geom(g).name.startswith(("kettle", "bucket"))]
    primitive = {mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_BOX}
    assert {int(m.geom_type[g]) for g in geoms} - {int(mujoco.mjtGeom.mjGEOM_SPHERE)} == {
        int(t) for t in primitive
    }
    assert m.body_mass[m.body("kettle").id] == pytest.approx(1.15, abs=0.01)
    assert m.body_mass[m.body("bucket").id] == pytest.approx(0.32, abs=0.01)
    np.testing.assert_allclose(m.geom_size[m.geom("table").id], [0.25, 0.5, 0.2])
    # the fork's points: handle (0, 0.15, 0.5) on hand 0's side, bucket mouth (0, -0.3, 0.5), spout tip
    # (0, -0.2, 0.57); 0.122 m from spout to bucket
    pts = task.points(env.state.sensordata)[0]
    np.testing.assert_allclose(pts, [[0.0, 0.15, 0.5], [0.0, -0.3, 0.5]], atol=2e-3)
    np.testing.assert_allclose(task.spout_point(env.state.sensordata)[0], [0.0, -0.2, 0.57], atol=2e-3)
    assert task.spout_distance(env.state.sensordata)[0] == pytest.approx(0.122, abs=2e-3)
    res = task.evaluate(env.state)
    fd = task.finger_distances(env.state, task.points(env.state.sensordata))[0]
    assert min(fd) > rewards.KETTLE_GATE_FD  # the hands start in front of the table, the gate closed
    assert res.reward[0] == pytest.approx(1.0 - fd.sum()) and not res.success[0] and not res.terminated[0]
    obs, _, done, _ = env.step(np.zeros((1, 52)))
    pos, quat = task.object_root_pose(env.state.qpos)
    np.testing.assert_allclose(obs[0, 398:405], [*pos[0], *quat[0, 1:], quat[0, 0]], atol=1e-6)
    np.testing.assert_allclose(obs[0, 411:417], task.points(env.state.sensordata)[0].ravel(), atol=1e-6)
    # kettle and bucket stand still on the table at zero action
    for _ in range(99):
        _, _, done, info = env.step(np.zeros((1, 52)))
        assert not done[0]
    pos, _ = task.object_root_pose(info["qpos"])
    np.testing.assert_allclose(pos[0], [0.0, 0.0, 0.5], atol=3e-3)
    b = _bucket_qadr(env)
    np.testing.assert_allclose(info["qpos"][0, b : b + 3], KETTLE_BUCKET_POS, atol=3e-3)
    env.close()


def test_a_bucket_under_the_spout_counts_and_the_success_latches() -> None:
    env = sim.make("Kettle", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    spout = task.spout_point(env.state.sensordata)[0].copy()
    for drop, ok in {0.0: True, 0.03: True, 0.045: True, 0.055: False, 0.07: False}.items():
        _placed(env, spout - a([0.0, 0.0, drop]))
        res = task.evaluate(env.state)
        assert task.spout_distance(env.state.sensordata)[0] == pytest.approx(drop, abs=1e-6)
        assert res.success[0] == ok, drop
        assert res.reward[0] == pytest.approx(_reward_of(task, env)), drop
    env.reset()
    _placed(env, spout - a([0.0, 0.0, 0.03]))
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert info["step_success"][0] and info["success"][0]
    _placed(env, a([0.0, -0.3, 0.5]))
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert not info["step_success"][0] and info["success"][0], "latched for the episode"
    env.close()


def test_the_bucket_off_the_table_resets() -> None:
    env = sim.make("Kettle", num_envs=2, seed=0)
    task = _task(env)
    start = env.state.qpos[0].copy()
    _placed(env, a([0.0, -0.7, 0.15]))
    assert task.evaluate(env.state).terminated.tolist() == [True, False]
    _, _, done, info = env.step(np.zeros((2, 52)))
    assert done.tolist() == [True, False] and not info["truncated"][0]
    np.testing.assert_array_equal(env.state.qpos[0], start)
    env.close()


APPROACH_OFFSETS = (a([0.0, 0.05, 0.0]), a([0.0, 0.0, 0.06]))
"""Where each hand's mean fingertip goes: hand 0 0.05 m outside (+y) the handle bar, hand 1 0.06 m
above the bucket's opening."""


def _approach(task: Kettle, tips0: np.ndarray, pts0: np.ndarray, step: int, lift: float = 0.0) -> np.ndarray:
    """Both bases moved (ramped over 30 steps) so that each hand's mean fingertip goes to its
    `APPROACH_OFFSETS` point (``lift`` m higher)."""
    action = np.zeros(52)
    for h in range(2):
        target = pts0[h] + APPROACH_OFFSETS[h] + a([0.0, 0.0, lift])
        action[26 * h : 26 * h + 3] = np.clip(
            (target - tips0[h]) / task.base_reach * min(1.0, step / 30), -1, 1
        )
    return action


def test_scripted_approach_and_pour_raise_the_reward_and_succeed() -> None:
    """The hands come to the handle and over the bucket (both fd < 0.7: the pouring term's gate
    opens), then, the hands lifted 0.2 m clear, a PD force on the bucket (``xfrc_applied``, gravity
    compensated) lifts it 0.04 m and carries it 0.1 m along +y under the spout; success follows once
    the spout is within 0.05 m of its opening, and at the approach's fingertip distances the poured
    state's reward is higher than the approach's."""
    env = sim.make("Kettle", num_envs=1, seed=0, autoreset=False)
    task, m = _task(env), env.model
    tips0 = task.fingertip_points(env.state.sensordata)[0].mean(axis=1)
    pts0 = task.points(env.state.sensordata)[0].copy()
    spout = task.spout_point(env.state.sensordata)[0].copy()
    rs = []
    for step in range(60):
        _, r, done, _ = env.step(_approach(task, tips0, pts0, step)[None])
        assert not done[0]
        rs.append(float(r[0]))
    fd = task.finger_distances(env.state, task.points(env.state.sensordata))[0]
    assert np.all(fd < rewards.KETTLE_GATE_FD), fd
    assert rs[-1] > rs[0] + 0.5, (rs[0], rs[-1])
    approached = rs[-1]
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = env.state.qpos[0], env.state.qvel[0]
    d.ctrl[:] = task.actions_to_ctrl(_approach(task, tips0, pts0, 60, lift=0.2)[None])[0]
    bucket = m.body("bucket").id
    weight = m.body_subtreemass[bucket] * -m.opt.gravity[2]
    b, bv = _bucket_qadr(env), int(m.jnt_dofadr[m.joint("bucket:joint").id])
    frame0 = d.qpos[b : b + 3].copy()
    waypoints = (frame0 + a([0.0, 0.0, 0.04]), spout - a([0.0, 0.0, 0.03 + BUCKET_MOUTH_HEIGHT]))
    dists = []
    for step in range(300):
        target = waypoints[0] if step < 100 else waypoints[1]
        err = target - d.qpos[b : b + 3]
        d.xfrc_applied[bucket, :3] = 60.0 * err - 8.0 * d.qvel[bv : bv + 3] + a([0.0, 0.0, weight])
        d.xfrc_applied[bucket, 3:] = -0.002 * d.qvel[bv + 3 : bv + 6]
        for _ in range(task.config.substeps):
            mujoco.mj_step(m, d)
        env.set_state([0], d.qpos.copy(), d.qvel.copy())
        res = task.evaluate(env.state)
        assert not res.terminated[0], step
        dists.append(float(task.spout_distance(env.state.sensordata)[0]))
        if res.success[0]:
            break
    assert res.success[0], dists[-1]
    assert dists[-1] < rewards.KETTLE_SUCCESS_DIST < 0.1 < dists[0]
    pos, _ = task.object_root_pose(env.state.qpos)
    np.testing.assert_allclose(pos[0], [0.0, 0.0, 0.5], atol=0.01, err_msg="the kettle stays put")
    poured = rewards.kettle_reward(fd[0], fd[1], a(dists[-1]))
    assert poured > approached + 0.1, (approached, poured)
    env.close()
