"""Observation indices follow Bi-DexHands' compute_full_state (docs/sim.md, "Observations")."""

from __future__ import annotations

import numpy as np

import sim
from sim import rotations as R


def test_catch_underarm_layout() -> None:
    env = sim.make("CatchUnderarm", num_envs=2, seed=0)
    action = np.random.default_rng(0).uniform(-0.5, 0.5, (2, 52))
    obs, _, _, info = env.step(action)
    st, task = env.state, env.task
    f = obs.astype(np.float64)
    np.testing.assert_allclose(f[:, 0:24], info["joint_pos"][:, 0], atol=1e-6)
    np.testing.assert_allclose(f[:, 24:48], np.clip(0.2 * st.qvel[:, task.hand_dadr[0]], -5, 5), atol=1e-5)
    np.testing.assert_allclose(f[:, 72:75], st.sensordata[:, task.s_tips[0][:3]], atol=1e-6)  # ff tip pos
    np.testing.assert_allclose(f[:, 167:170], st.sensordata[:, task.s_mount_pos[0]], atol=1e-6)
    np.testing.assert_allclose(f[:, 173:199], action[:, :26], atol=1e-6)  # hand 0's 26 actions
    np.testing.assert_allclose(f[:, 199:223], info["joint_pos"][:, 1], atol=1e-6)  # hand 1 starts at 199
    np.testing.assert_allclose(f[:, 372:398], action[:, 26:], atol=1e-6)
    pos, quat = task.object_pose(st.qpos)
    np.testing.assert_allclose(f[:, 398:401], pos[:, 0], atol=1e-6)
    np.testing.assert_allclose(f[:, 401:405], R.wxyz_to_xyzw(quat[:, 0]), atol=1e-6)  # xyzw like Isaac
    np.testing.assert_allclose(f[:, 411:414], st.goal_pos[:, 0], atol=1e-6)
    np.testing.assert_allclose(f[:, 414:418], R.wxyz_to_xyzw(st.goal_quat[:, 0]), atol=1e-6)
    env.close()


def test_hand_over_and_shadow_hand_layouts() -> None:
    env = sim.make("HandOver", num_envs=1, seed=0)
    action = np.full((1, 40), 0.25)
    obs, _, _, _ = env.step(action)
    np.testing.assert_allclose(obs[0, 167:187], 0.25)  # no base pose: actions right after the wrenches
    np.testing.assert_allclose(obs[0, 354:374], 0.25)
    env.close()
    env = sim.make("ShadowHand", num_envs=1, seed=0)
    obs, _, _, info = env.step(np.full((1, 20), -0.5))
    np.testing.assert_allclose(obs[0, 191:211], -0.5)  # actions last
    pos, _ = env.task.object_pose(info["qpos"])
    np.testing.assert_allclose(obs[0, 72:75], pos[0, 0], atol=1e-6)  # object block after joint force
    np.testing.assert_allclose(obs[0, 85:88], env.state.goal_pos[0, 0], atol=1e-6)
    env.close()
