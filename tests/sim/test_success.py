"""Teleported states: object at goal -> success and the maximal reward term; dropped -> reset."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim import rewards
from sim import rotations as R
from sim.registry import TASKS
from sim.tasks.catch import CatchTask
from sim.tasks.lift_underarm import LiftUnderarm
from sim.tasks.table import TableTask
from sim.vec import VecEnv

# The object-to-goal tasks; the table tasks' fingertip-gated rules are in test_table_tasks.py,
# GraspAndPlace's and LiftUnderarm's (palm-gated, a pot at its goal leaves the palms behind: a reset)
# in test_grasp_lift_tasks.py, and the articulated tasks' (sim.tasks.articulated, TableTask
# subclasses with no free object and no goal: their hinges move) in test_articulated_tasks.py, and
# Pen's and Scissors' (their loose objects have no goal either: a slide or hinge opens) in
# test_pen_scissors_tasks.py. ShadowHand's is below; ReOrientation's (a goal reached redraws both
# goals and the episode goes on) in test_re_orientation_task.py.
CATCH_TASKS = [
    t
    for t in TASKS
    if t not in ("ShadowHand", "ReOrientation") and not issubclass(TASKS[t], (TableTask, LiftUnderarm))
]


def _at_goal(env: VecEnv) -> np.ndarray:
    """qpos of env 0 with every object at its goal pose, at rest."""
    task, st = env.task, env.state
    qpos = st.qpos[0].copy()
    for k in range(task.n_objects):
        a = task.obj_qadr[k]
        qpos[a : a + 3] = st.goal_pos[0, k]
        qpos[a + 3 : a + 7] = st.goal_quat[0, k]
    return qpos


def _errors(
    env: VecEnv, qpos: np.ndarray, goal_quat: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    pos, quat = env.task.object_pose(qpos[None])
    d = np.linalg.norm(env.state.goal_pos[0] - pos[0], axis=-1)
    rot = R.rotation_distance(quat[0], env.state.goal_quat[0] if goal_quat is None else goal_quat)
    return d, rot


def _expected_reward(task: str, d: np.ndarray, rot: np.ndarray) -> float:
    if task == "TwoCatchUnderarm":
        return float(rewards.two_catch_reward(d[0], rot[0], d[1], rot[1]))
    if task == "TwoCatchAbreast":
        return float(rewards.two_catch_abreast_reward(d[0], d[1]))
    scale = TASKS[task].dist_scale  # type: ignore[attr-defined]
    return float(rewards.catch_reward(d[0], rot[0], scale))


@pytest.mark.parametrize("task", CATCH_TASKS)
def test_object_at_goal_is_success_with_maximal_reward(task: str) -> None:
    env = sim.make(task, num_envs=1, seed=1)
    env.set_state([0], _at_goal(env))
    _, reward, done, info = env.step(np.zeros((1, env.act_dim)))
    d, rot = _errors(env, info["qpos"][0])
    assert np.all(d < 0.01), "one 1/60 s step of free fall moves the object ~1.4 mm"
    assert info["success"][0] and info["step_success"][0] and not done[0]
    assert reward[0] == pytest.approx(_expected_reward(task, d, rot), rel=1e-5)
    best = 2.0 if task == "TwoCatchUnderarm" else 1.0
    assert reward[0] > 0.9 * best
    # Latched: move the object back to its start; success stays until the episode resets.
    env.set_state([0], env.task.sample_reset(np.random.default_rng(0)).qpos)
    _, reward2, done2, info2 = env.step(np.zeros((1, env.act_dim)))
    assert info2["success"][0] and reward2[0] < 0.5 * reward[0]
    assert not info2["step_success"][0], "step_success is this step's test alone"
    env.close()


@pytest.mark.parametrize("task", [*CATCH_TASKS, "LiftUnderarm"])
def test_dropped_object_resets(task: str) -> None:
    env = sim.make(task, num_envs=2, seed=2)
    qpos = env.state.qpos.copy()
    a = env.task.obj_qadr[0]
    qpos[0, a : a + 3] = [0.3, 0.3, 0.05]  # on the floor, below every drop line (0.1, 0.2, 0.3)
    env.set_state([0, 1], qpos)
    obs, _, done, info = env.step(np.zeros((2, env.act_dim)))
    np.testing.assert_array_equal(done, [True, False])
    assert not info["truncated"][0] and not info["success"][0]
    assert info["qpos"][0, a + 2] < 0.1, "info shows the state before the reset"
    assert env.state.progress[0] == 0 and env.state.progress[1] == 1
    start = np.asarray(env.task.config.objects[0].pos)
    assert np.linalg.norm(env.state.qpos[0, a : a + 3] - start) < 0.02, "the object is back at its start"
    assert not np.array_equal(obs[0], info["final_obs"][0]), "final_obs keeps the dropped state"
    np.testing.assert_array_equal(obs[1], info["final_obs"][1])
    env.close()


@pytest.mark.parametrize("task", [t for t in CATCH_TASKS if getattr(TASKS[t], "drift_limit", None)])
def test_base_drift_resets(task: str) -> None:
    env = sim.make(task, num_envs=1, seed=3)
    limit = TASKS[task].drift_limit  # type: ignore[attr-defined]
    assert isinstance(env.task, CatchTask)
    qpos = env.state.qpos[0].copy()
    qpos[env.task.base_qadr[0][0]] += limit + 0.1  # push hand 0's base along x
    env.set_state([0], qpos)
    _, _, done, info = env.step(np.zeros((1, env.act_dim)))
    assert done[0] and not info["truncated"][0]


def test_timeout_truncates_at_episode_length() -> None:
    env = sim.make("HandOver", num_envs=1, seed=4)
    for t in range(env.episode_length):
        _, _, done, info = env.step(np.zeros((1, env.act_dim)))
        assert done[0] == (t == env.episode_length - 1)
    assert info["truncated"][0]
    env.close()


def test_shadow_hand_goal_reached_draws_a_new_goal() -> None:
    env = sim.make("ShadowHand", num_envs=1, seed=5)
    old_goal = env.state.goal_quat[0, 0].copy()
    env.set_state([0], _at_goal(env))
    _, reward, done, info = env.step(np.zeros((1, 20)))
    d, rot = _errors(env, info["qpos"][0], old_goal)
    assert rot[0] <= 0.1 and info["success"][0] and not done[0]
    expected = rewards.shadow_hand_reward(d, rot, np.zeros((1, 20)))[0]
    assert reward[0] == pytest.approx(expected, rel=1e-5) and reward[0] > 250.0
    assert not np.allclose(env.state.goal_quat[0, 0], old_goal), "a new goal orientation is drawn"
    g = env.task.goal_qadr[0]
    np.testing.assert_allclose(env.state.qpos[0, g + 3 : g + 7], env.state.goal_quat[0, 0])
    env.close()


def test_shadow_hand_cube_falling_away_resets() -> None:
    env = sim.make("ShadowHand", num_envs=1, seed=6)
    qpos = env.state.qpos[0].copy()
    a = env.task.obj_qadr[0]
    qpos[a : a + 3] = [0.3, -0.39, 0.03]  # 0.3 m from the target: d >= 0.24
    env.set_state([0], qpos)
    _, reward, done, info = env.step(np.zeros((1, 20)))
    assert done[0] and not info["truncated"][0] and not info["success"][0]
    assert reward[0] < -2.0  # -10 d with d ~ 0.6
    env.close()
