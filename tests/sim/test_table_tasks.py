"""PushBlock and BlockStack: reward and success formulas against hand-computed cases, observation
layout, teleported goal states, and scripted motions that show each task can be made progress on."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import sim
from sim import rewards
from sim.tasks.base import BatchState
from sim.tasks.table import CUBE_REST_Z, BlockStack, PushBlock
from sim.vec import VecEnv

# --------------------------------------------------------------------- formulas (sim/rewards.py)


def test_fingertip_distance_sums_the_five_tips() -> None:
    point = np.zeros((1, 3))
    tips = np.array([[[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3], [0.3, 0.4, 0], [0, 0, 0]]])
    assert rewards.fingertip_distance(tips, point)[0] == pytest.approx(0.1 + 0.2 + 0.3 + 0.5)


def test_push_block_reward_hand_cases() -> None:
    a = np.array
    # Hands far (fd 1.0 each): only the approach terms, 0.2 * 0.2 * 2.
    assert rewards.push_block_reward(a(1.0), a(1.0), a(0.2), a(0.2)) == pytest.approx(0.08)
    # Both hands on their blocks (fd 0.5, the gate is <=), blocks at the start (d 0.2 each).
    expected = 0.2 * 0.7 * 2 + 5 * math.exp(-0.8) - 2
    assert rewards.push_block_reward(a(0.5), a(0.5), a(0.2), a(0.2)) == pytest.approx(expected)
    # Both blocks at their goals with the fingertips on them: 0.48 + 5 - 2.
    assert rewards.push_block_reward(a(0.0), a(0.0), a(0.0), a(0.0)) == pytest.approx(3.48)
    # One hand off its block closes the gate.
    assert rewards.push_block_reward(a(0.0), a(0.51), a(0.0), a(0.0)) == pytest.approx(0.24 + 0.2 * 0.69)


def test_push_block_score_hand_cases() -> None:
    d_r = np.array([0.0, 0.1, 0.05, 0.2, 0.3])
    d_l = np.array([0.0, 0.1, 0.15, 0.05, 0.3])
    np.testing.assert_allclose(rewards.push_block_score(d_r, d_l), [1.0, 1.0, 0.5, 0.5, 0.0])


def test_block_stack_reward_hand_cases() -> None:
    a, s1 = np.array, 0.675
    # Start pose: fd 0.54 each (gate closed), d1 = |(0, -0.1, 0.625) - s1| = sqrt(0.01 + 0.0025), d2 = 0.1.
    d1 = math.sqrt(0.0125)
    assert rewards.block_stack_reward(a(0.54), a(0.54), a(d1), a(0.1), a(0.625), s1) == pytest.approx(0.42)
    # Hands on the blocks: + 2 * (0.24 - d1 - d2).
    got = rewards.block_stack_reward(a(0.3), a(0.2), a(d1), a(0.1), a(0.625), s1)
    assert got == pytest.approx(1.0 + 2 * (0.24 - d1 - 0.1))
    # Stacked exactly: 1.5 - 0.4 + 2 * 0.24 + 50 * 0.05.
    assert rewards.block_stack_reward(a(0.2), a(0.2), a(0.0), a(0.0), a(s1), s1) == pytest.approx(4.08)
    # Top block 0.06 m from s1 (inside the 0.07 window) and 0.01 m low: 50 * 0.04.
    _, stack = rewards.block_stack_terms(a(0.06), a(0.0), a(s1 - 0.01), s1)
    assert stack == pytest.approx(2.0)
    np.testing.assert_array_equal(
        rewards.block_stack_success(
            np.array([0.0, 0.0, 0.07, 0.0]),
            np.array([0.0, 0.0, 0.0, 0.069]),
            np.array([s1, 0.64, s1, 0.70]),
            s1,
        ),
        [
            True,
            False,
            False,
            True,
        ],  # 50 * (0.05 - 0.035) = 0.75 <= 1; d1 = 0.07 is outside; 0.025 off -> 1.25
    )


# --------------------------------------------------------------------- scene and observations


@pytest.mark.parametrize("cls", [PushBlock, BlockStack])
def test_scene_has_a_table_and_blocks_at_rest(cls: type) -> None:
    env = sim.make(cls.name, num_envs=1, seed=0)
    try:
        m = env.model
        table = m.geom("table")
        assert table.size[2] * 2 == pytest.approx(0.6) and m.geom_conaffinity[table.id] == 1
        start = env.state.qpos[0, env.task.index.obj_pos_cols].copy()
        for _ in range(30):  # zero action: nothing touches the blocks, they rest on the table
            _, _, done, info = env.step(np.zeros((1, 52)))
            assert not done[0]
        np.testing.assert_allclose(info["qpos"][0, env.task.index.obj_pos_cols], start, atol=2e-3)
        assert np.all(start[:, 2] == pytest.approx(CUBE_REST_Z))
    finally:
        env.close()


def test_push_block_observation_layout() -> None:
    env = sim.make("PushBlock", num_envs=1, seed=0)
    obs, _, _, info = env.step(np.full((1, 52), 0.1))
    pos = info["qpos"][0, env.task.index.obj_pos_cols]
    np.testing.assert_allclose(obs[0, 398:401], pos[0], atol=1e-6)  # block 0 pose first
    np.testing.assert_allclose(obs[0, 411:414], pos[0], atol=1e-6)
    np.testing.assert_allclose(obs[0, 414:417], pos[1], atol=1e-6)
    np.testing.assert_allclose(obs[0, 417:420], [-0.2, -0.2, CUBE_REST_Z], atol=1e-6)  # left goal
    np.testing.assert_allclose(obs[0, 420:423], [-0.2, 0.2, CUBE_REST_Z], atol=1e-6)  # right goal
    np.testing.assert_array_equal(obs[0, 423:428], 0.0)
    np.testing.assert_allclose(obs[0, 372:398], 0.1, atol=1e-6)  # hand 1's actions end the hands
    env.close()


def test_block_stack_observation_layout() -> None:
    env = sim.make("BlockStack", num_envs=1, seed=0)
    obs, _, _, info = env.step(np.zeros((1, 52)))
    q = info["qpos"][0]
    for k, start in ((0, 398), (1, 411)):
        a = env.task.obj_qadr[k]
        np.testing.assert_allclose(obs[0, start : start + 3], q[a : a + 3], atol=1e-6)
        np.testing.assert_allclose(obs[0, start + 3 : start + 7], q[[a + 4, a + 5, a + 6, a + 3]], atol=1e-6)
    np.testing.assert_array_equal(obs[0, 424:428], 0.0)
    env.close()


# --------------------------------------------------------------------- teleported states


def _with_blocks(env: VecEnv, block_pos: np.ndarray, tips_on_blocks: bool) -> BatchState:
    """Env 0's batch with the blocks at ``block_pos [2, 3]``; optionally every fingertip point of hand
    ``h`` on block ``h`` (fd = 0). The hooks read only these arrays."""
    task, st = env.task, env.state
    qpos, sens = st.qpos[:1].copy(), st.sensordata[:1].copy()
    qpos[0, task.index.obj_pos_cols] = block_pos
    if tips_on_blocks:
        for h in range(2):
            sens[0, task.index.s_tip_pos[h]] = block_pos[h] - np.array(
                [0.0, 0.0, 0.02]
            )  # point = pos + 0.02 z
            sens[0, task.index.s_tip_quat[h]] = [1.0, 0.0, 0.0, 0.0]
    return replace(st, qpos=qpos, sensordata=sens)


def _goals(env: VecEnv) -> np.ndarray:
    return env.state.goal_pos[0].copy()


def test_push_block_teleported_goal_states() -> None:
    # autoreset off: a block teleported to its goal leaves its hand's fingertips > 1.2 m away (a reset)
    env = sim.make("PushBlock", num_envs=1, seed=0, autoreset=False)
    task, goals = env.task, _goals(env)
    start = env.state.qpos[0, task.index.obj_pos_cols].copy()
    res = task.evaluate(_with_blocks(env, goals, tips_on_blocks=True))
    assert res.score[0] == 1.0 and res.success[0] and not res.terminated[0]
    assert res.reward[0] == pytest.approx(3.48)
    one = np.stack([goals[0], start[1]])
    res = task.evaluate(_with_blocks(env, one, tips_on_blocks=True))
    assert res.score[0] == 0.5 and not res.success[0]
    assert res.reward[0] == pytest.approx(0.48 + 5 * math.exp(-0.4) - 2)
    # Through the env: the latch keeps the episode's best score; success means both blocks.
    qpos = env.state.qpos[0].copy()
    qpos[task.index.obj_pos_cols] = one
    env.set_state([0], qpos)
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert info["success_score"][0] == 0.5 and not info["success"][0]
    qpos[task.index.obj_pos_cols] = goals
    env.set_state([0], qpos)
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert info["success_score"][0] == 1.0 and info["success"][0] and info["step_success"][0]
    qpos[task.index.obj_pos_cols] = start
    env.set_state([0], qpos)
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert info["success_score"][0] == 1.0 and info["success"][0] and not info["step_success"][0]
    env.close()


def test_block_stack_teleported_stack_is_success() -> None:
    env = sim.make("BlockStack", num_envs=1, seed=0, autoreset=False)
    task, goals = env.task, _goals(env)
    np.testing.assert_allclose(goals, [[0.0, 0.0, 0.625], [0.0, 0.0, 0.675]])
    res = task.evaluate(_with_blocks(env, goals, tips_on_blocks=True))
    assert res.success[0] and res.score[0] == 1.0 and res.reward[0] == pytest.approx(1.5 + 0.48 + 2.5)
    side_by_side = np.array([[0.0, 0.03, 0.625], [0.0, -0.03, 0.625]])  # within 0.07 but not stacked
    res = task.evaluate(_with_blocks(env, side_by_side, tips_on_blocks=True))
    assert not res.success[0] and res.reward[0] < 3.0
    # A real stack in the simulator holds and is latched as success.
    qpos = env.state.qpos[0].copy()
    qpos[task.index.obj_pos_cols] = goals
    env.set_state([0], qpos)
    for _ in range(5):
        _, _, _, info = env.step(np.zeros((1, 52)))
        assert info["step_success"][0], "the stack holds"
    assert info["success"][0] and info["success_score"][0] == 1.0
    env.close()


@pytest.mark.parametrize("cls", [PushBlock, BlockStack])
def test_reward_rises_as_the_blocks_move_to_their_goals_under_the_fingertips(cls: type) -> None:
    env = sim.make(cls.name, num_envs=1, seed=0)
    start, goals = env.state.qpos[0, env.task.index.obj_pos_cols].copy(), _goals(env)
    rs = []
    for t in np.linspace(0.0, 1.0, 6):
        st = _with_blocks(env, (1 - t) * start + t * goals, tips_on_blocks=True)
        rs.append(float(env.task.evaluate(st).reward[0]))
    assert np.all(np.diff(rs) > 0), rs
    env.close()


@pytest.mark.parametrize("cls", [PushBlock, BlockStack])
def test_fingertips_far_from_a_block_reset(cls: type) -> None:
    env = sim.make(cls.name, num_envs=1, seed=0)
    qpos = env.state.qpos[0].copy()
    qpos[env.task.obj_qadr[1] + 1] += 0.5 if cls is PushBlock else -0.3  # hand 1's block slides away
    env.set_state([0], qpos)
    _, _, done, info = env.step(np.zeros((1, 52)))
    assert done[0] and not info["truncated"][0]
    env.close()


# --------------------------------------------------------------------- scripted motions


def test_scripted_push_solves_push_block() -> None:
    """Both bases go down 0.15 m, then forward (−x) 0.3 m: the fingers push the blocks to their goals."""
    env = sim.make("PushBlock", num_envs=2, seed=0)
    action = np.zeros((2, 52))
    rewards_seen = []
    for t in range(100):
        for h in (0, 26):
            action[1, h + 2] = -0.5  # env 1 only; env 0 holds still
            action[1, h] = 0.0 if t < 30 else max(-1.0, -(t - 30) / 40)
        _, reward, done, info = env.step(action)
        assert not done.any()
        rewards_seen.append(reward)
    hold, push = np.mean(rewards_seen[-20:], axis=0)
    assert push > 2.5 > 0.2 > hold, (hold, push)
    assert info["success"].tolist() == [False, True] and info["success_score"].tolist() == [0.0, 1.0]
    env.close()


def test_scripted_reach_raises_block_stack_reward() -> None:
    """Both bases move 0.05 m inwards and down: the fingertips close on the blocks (fd < 0.5 both),
    which also opens the lift term."""
    env = sim.make("BlockStack", num_envs=2, seed=0)
    action = np.zeros((2, 52))
    action[1, [1, 27]] = [-0.05 / 0.3, 0.05 / 0.3]
    action[1, [2, 28]] = -0.05 / 0.3
    late = []
    for t in range(40):
        _, reward, done, _ = env.step(action)
        assert not done.any()
        if t >= 20:
            late.append(reward)
    hold, reach = np.mean(late, axis=0)
    assert reach > hold + 0.4, (hold, reach)
    env.close()
