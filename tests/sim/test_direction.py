"""Each task is solvable in principle: reward rises toward the goal, and a scripted policy raises it."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim import rotations as R
from sim.registry import TASKS
from sim.tasks.lift_underarm import LiftUnderarm
from sim.tasks.table import TableTask


def _slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    rel = R.quat_mul(R.quat_conj(q0), q1)
    if rel[0] < 0:
        rel = -rel
    angle = 2.0 * np.arccos(np.clip(rel[0], -1.0, 1.0))
    axis = rel[1:] / max(np.linalg.norm(rel[1:]), 1e-12)
    return R.quat_mul(q0, R.quat_from_angle_axis(t * angle, axis))


@pytest.mark.parametrize("task", [t for t in TASKS if not issubclass(TASKS[t], (TableTask, LiftUnderarm))])
def test_reward_rises_along_the_path_to_the_goal(task: str) -> None:
    """Teleport every object along start -> goal (position and orientation); reward must rise.

    The table tasks (GraspAndPlace among them) pay for moving the object only with the fingertips
    near it, and LiftUnderarm only with both palms at the handles, so the hands must come along;
    their versions are in test_table_tasks.py and test_grasp_lift_tasks.py. The articulated tasks
    (TableTask subclasses) have no goal to teleport to; test_articulated_tasks.py presses and turns
    their hinges, test_pen_scissors_tasks.py pulls Pen's cap and opens Scissors' blades."""
    env = sim.make(task, num_envs=1, seed=11)
    start = env.state.qpos[0].copy()
    rewards = []
    for t in np.linspace(0.0, 1.0, 5):
        qpos = start.copy()
        for k in range(env.task.n_objects):
            a = env.task.obj_qadr[k]
            qpos[a : a + 3] = (1 - t) * start[a : a + 3] + t * env.state.goal_pos[0, k]
            qpos[a + 3 : a + 7] = _slerp(start[a + 3 : a + 7], env.state.goal_quat[0, k], t)
        env.set_state([0], qpos)
        # Evaluate the teleported state itself: the hooks read the batch arrays only.
        rewards.append(float(env.task.evaluate(env.state).reward[0]))
    assert np.all(np.diff(rewards) > 0), rewards
    env.close()


@pytest.mark.parametrize("task", ["CatchUnderarm", "TwoCatchUnderarm"])
def test_scripted_carry_beats_holding_still(task: str) -> None:
    """Both free bases slide toward each other (hand 0 to −y, hand 1 to +y) carrying the eggs."""
    env = sim.make(task, num_envs=2, seed=12)
    action = np.zeros((2, env.act_dim))
    action[1, 1] = -1.0  # env 1: hand 0's base y target −0.1 m
    action[1, 26 + 1] = 1.0  # hand 1's base y target +0.1 m
    late = []
    for t in range(60):
        _, reward, done, _ = env.step(action)
        assert not done.any()
        if t >= 40:
            late.append(reward)
    hold, carry = np.mean(late, axis=0)
    assert carry > 1.5 * hold, (hold, carry)
    env.close()
