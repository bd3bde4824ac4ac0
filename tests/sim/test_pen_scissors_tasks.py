"""The free-floating articulated tasks (Pen and Scissors): reward and success formulas against hand-computed
cases, the loose object with its joint in qpos and the observation layout, placed joint states,
resets, and motions that move the reward the right way."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

import sim
from sim import rewards
from sim.articulated import PEN_RANGE, SCISSORS_RANGE, SCISSORS_START, pen_point_distance, scissors_point1
from sim.tasks.free_articulated import PEN_POS, SCISSORS_POS, FreeArticulatedTask
from sim.vec import VecEnv

a = np.array

# --------------------------------------------------------------------- formulas (sim/rewards.py)


def test_pen_reward_hand_cases() -> None:
    # Closed (points 0.16 apart), both hands near: the pull term 5 * 0.16 - 0.8 is 0.
    assert rewards.pen_reward(a(0.3), a(0.4), a(0.16)) == pytest.approx(math.exp(-3) + math.exp(-4))
    # Pulled to 0.31 m: 5 * 0.31 - 0.8 = 0.75 on top; success since 1.55 > 1.5.
    assert rewards.pen_reward(a(0.3), a(0.3), a(0.31)) == pytest.approx(2 * math.exp(-3) + 0.75)
    # The gate is strict at fd 0.75: a hand away leaves only the exp terms.
    assert rewards.pen_reward(a(0.3), a(0.75), a(0.31)) == pytest.approx(math.exp(-3) + math.exp(-7.5))
    # Closer than the closed pen the pull term is negative (the fork's raw formula).
    assert rewards.pen_reward(a(0.0), a(0.0), a(0.1)) == pytest.approx(2 - 0.3)
    np.testing.assert_array_equal(rewards.pen_success(a([0.16, 0.29, 0.2999, 0.3001, 0.65])), [0, 0, 0, 1, 1])


# --------------------------------------------------------------------- helpers


def _task(env: VecEnv) -> FreeArticulatedTask:
    assert isinstance(env.task, FreeArticulatedTask)
    return env.task


def _placed(env: VecEnv, angles: list[float], near: bool = True) -> np.ndarray:
    """Env 0's qpos with the object's joint at ``angles`` and, if ``near``, each hand's base slid so
    that its four fingers' mean tip is 0.03 m above its task point (fingers straight, as at reset)."""
    task = _task(env)
    qpos = env.state.qpos[0].copy()
    qpos[task.joint_qadr] = angles
    env.set_state([0], qpos)
    if near:
        tips = task.fingertip_points(env.state.sensordata)[0, :, :4].mean(axis=1)
        pts = task.points(env.state.sensordata)[0]
        for h in range(2):
            base = task.base_qadr[h]
            assert base is not None
            qpos[base[:3]] += pts[h] + a([0.0, 0.0, 0.03]) - tips[h]
        env.set_state([0], qpos)
    return qpos


def _expected_pen(task: FreeArticulatedTask, env: VecEnv) -> tuple[float, bool]:
    tips, pts = task.fingertip_points(env.state.sensordata), task.points(env.state.sensordata)
    fd = [rewards.fingertip_distance(tips[:, h], pts[:, h])[0] for h in range(2)]
    dist = float(np.linalg.norm(pts[0, 0] - pts[0, 1]))
    gate = max(fd) < 0.75
    return math.exp(-10 * fd[0]) + math.exp(-10 * fd[1]) + gate * (5 * dist - 0.8), 5 * dist > 1.5


# --------------------------------------------------------------------- Pen


def test_pen_is_loose_primitive_with_its_cap_slide_in_qpos() -> None:
    env = sim.make("Pen", num_envs=1, seed=0)
    m, task = env.model, _task(env)
    root = m.body("pen")
    assert m.body_weldid[root.id] != 0 and m.jnt_type[m.joint("pen:joint").id] == mujoco.mjtJoint.mjJNT_FREE
    j = m.joint("pen:slide")
    assert m.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_SLIDE and m.jnt_limited[j.id]
    np.testing.assert_allclose(m.jnt_range[j.id], [0.0, PEN_RANGE])
    assert m.dof_damping[m.jnt_dofadr[j.id]] > 0 and m.dof_frictionloss[m.jnt_dofadr[j.id]] > 0
    for g in ("pen:barrel", "pen:cap"):
        assert m.geom_type[m.geom(g).id] == mujoco.mjtGeom.mjGEOM_CAPSULE
    assert m.geom("table").size[2] * 2 == pytest.approx(0.6)
    # Closed: the cap point (hand 0's) on +y, the barrel point on −y, 0.16 m apart on the pen's axis.
    pts = task.points(env.state.sensordata)[0]
    np.testing.assert_allclose(pts, [[0.0, 0.09, PEN_POS[2]], [0.0, -0.07, PEN_POS[2]]], atol=1e-9)
    # A stored qpos reproduces the opened pen: the cap point moves out along +y by the slide.
    _placed(env, [0.2], near=False)
    pts = task.points(env.state.sensordata)[0]
    assert pts[0, 1] == pytest.approx(0.29) and np.linalg.norm(pts[0] - pts[1]) == pytest.approx(0.36)
    assert pen_point_distance(a(0.2)) == pytest.approx(0.36)
    # At zero action the pen lies still on the table and the cap stays closed for a whole episode.
    env.reset()
    for t in range(env.episode_length):
        _, _, done, info = env.step(np.zeros((1, 52)))
        assert done[0] == (t == env.episode_length - 1)
    pos, _ = task.object_root_pose(info["qpos"])
    np.testing.assert_allclose(pos[0], PEN_POS, atol=2e-3)
    assert abs(task.joint_angles(info["qpos"])[0, 0]) < 1e-3 and info["truncated"][0]


def test_pen_observation_layout() -> None:
    env = sim.make("Pen", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    _placed(env, [0.05], near=False)
    obs, _, _, info = env.step(np.full((1, 52), 0.05))
    np.testing.assert_allclose(obs[0, 372:398], 0.05, atol=1e-6)  # hand 1's last actions
    pos, quat = task.object_root_pose(info["qpos"])
    np.testing.assert_allclose(obs[0, 398:401], pos[0], atol=1e-6)
    np.testing.assert_allclose(obs[0, 401:405], quat[0, [1, 2, 3, 0]], atol=1e-6)  # xyzw
    v = task.root_vadr
    np.testing.assert_allclose(obs[0, 405:408], info["qvel"][0, v : v + 3], atol=1e-6)
    np.testing.assert_allclose(obs[0, 411:417], task.points(env.state.sensordata)[0].ravel(), atol=1e-6)
    assert obs[0, 412] - obs[0, 415] == pytest.approx(0.21, abs=1e-3), "cap point y − barrel point y"
    env.close()


def test_pen_placed_cap_is_success_and_latched() -> None:
    env = sim.make("Pen", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    res = task.evaluate(env.state)
    expected, _ = _expected_pen(task, env)
    assert not res.success[0] and not res.terminated[0] and res.reward[0] == pytest.approx(expected)
    for q, success in ((0.0, False), (0.1, False), (0.139, False), (0.141, True), (PEN_RANGE, True)):
        _placed(env, [q])
        res = task.evaluate(env.state)
        expected, ok = _expected_pen(task, env)
        assert res.success[0] == ok == success and res.score[0] == float(success), q
        assert res.reward[0] == pytest.approx(expected, rel=1e-6), q
    assert res.reward[0] > 1.5, "both hands near and the cap at its limit: 5 * 0.652 - 0.8 on top"
    # Through the env: the pulled cap is this step's success and stays latched once closed again.
    _placed(env, [0.2])
    _, _, done, info = env.step(np.zeros((1, 52)))
    assert info["step_success"][0] and info["success"][0] and not done[0]
    _placed(env, [0.0])
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert info["success"][0] and not info["step_success"][0]
    env.close()


def test_pulling_the_cap_out_with_both_hands_near_raises_the_reward() -> None:
    env = sim.make("Pen", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    rs = []
    for q in np.linspace(0.0, 0.3, 7):
        _placed(env, [float(q)])
        fd = task.finger_distances(env.state, task.points(env.state.sensordata))[0]
        assert np.all(fd < 0.75), fd
        rs.append(float(task.evaluate(env.state).reward[0]))
    assert np.all(np.diff(rs) > 0.2), rs  # 5 * 0.05 per step of the cap, the hands following it
    env.close()


def test_pen_resets_when_a_hand_leaves_and_comes_back_closed() -> None:
    env = sim.make("Pen", num_envs=2, seed=0)
    task = _task(env)
    qpos = _placed(env, [0.2], near=False)
    base = task.base_qadr[0]
    assert base is not None
    qpos[base[0]] += 0.3  # hand 0 pulled 0.3 m back (+x): its 5 tips ~0.3 m further from the cap
    env.set_state([0], qpos)
    assert task.finger_distances(env.state, task.points(env.state.sensordata))[0, 0] >= 1.5
    _, _, done, info = env.step(np.zeros((2, 52)))
    np.testing.assert_array_equal(done, [True, False])
    assert not info["truncated"][0] and info["success"][0], "the opened cap was this episode's success"
    assert task.joint_angles(env.state.qpos)[0, 0] == 0.0, "reset closes the cap"
    np.testing.assert_allclose(task.object_root_pose(env.state.qpos)[0][0], PEN_POS)
    assert not env.state.success[0]
    env.close()


def test_scripted_press_and_drag_pulls_the_cap_out() -> None:
    """Env 1: both hands, fingers straight and tilted 0.3 rad down, come over their points, press
    the pen 0.02 m and then drag, hand 0's fingertips 0.04 m ahead of the cap point along +y, hand
    1's 0.012 m behind the barrel's along −y (closed loop on the tips). Env 0 holds still."""
    env = sim.make("Pen", num_envs=2, seed=0)
    task = _task(env)
    ix = task.index
    straight = -(ix.finger_hi + ix.finger_lo) / (ix.finger_hi - ix.finger_lo)  # joint targets 0
    pts0 = task.points(env.state.sensordata)[1]
    base0 = [env.state.qpos[1, task.base_qadr[h][:3]].copy() for h in range(2)]  # type: ignore[index]
    rs = []
    for step in range(125):
        action = np.zeros((2, 52))
        tips = task.fingertip_points(env.state.sensordata)[1, :, :4].mean(axis=1)
        now = task.points(env.state.sensordata)[1]
        for h, lead in ((0, 0.04), (1, -0.012)):
            target = pts0[h].copy()
            target[2] += 0.015 + (0.05 if step < 25 else -0.005)
            if step >= 45:
                target[:2] = now[h, :2] + a([0.0, lead])
            cur = env.state.qpos[1, task.base_qadr[h][:3]] - base0[h]  # type: ignore[index]
            action[1, 26 * h : 26 * h + 3] = np.clip((cur + target - tips[h]) / task.base_reach, -1, 1)
            action[1, 26 * h + 4] = -0.3 / 0.5
            action[1, 26 * h + 6 : 26 * h + 26] = straight[h]
        _, reward, done, info = env.step(action)
        if step < 124:
            assert not done.any(), step
        rs.append(reward)
    q = task.joint_angles(info["qpos"])[:, 0]
    assert q[0] == pytest.approx(0.0, abs=1e-3) and q[1] > 0.04, q
    assert rs[-1][1] > rs[45][1] + 0.15 > rs[-1][0] + 0.15, (rs[45], rs[-1])
    env.close()


# --------------------------------------------------------------------- Scissors


def test_scissors_reward_hand_cases() -> None:
    # Closed at the reset angle, both hands near (fd 0.3): the opening term 5 * (0.59 - 0.59) is 0.
    assert rewards.scissors_reward(a(0.3), a(0.3), a(-0.59)) == pytest.approx(1.4)
    # Opened to q = -0.29: 5 * 0.3 = 1.5 on top; at the upper limit 0.4: 4.95.
    assert rewards.scissors_reward(a(0.3), a(0.3), a(-0.29)) == pytest.approx(2.9)
    assert rewards.scissors_reward(a(0.3), a(0.69), a(0.4)) == pytest.approx(2 + 4.95 - 0.99)
    # The gate is strict at fd 0.7.
    assert rewards.scissors_reward(a(0.3), a(0.7), a(0.4)) == pytest.approx(1.0)
    np.testing.assert_allclose(rewards.scissors_up_rew(a(0.3), a(0.3), a(-0.597)), -0.035)
    np.testing.assert_array_equal(
        rewards.scissors_success(a([-0.59, -0.31, -0.3, -0.299, 0.4])), [0, 0, 0, 1, 1]
    )


def test_scissors_are_loose_primitive_with_the_hinge_in_qpos() -> None:
    env = sim.make("Scissors", num_envs=1, seed=0)
    m, task = env.model, _task(env)
    assert m.body_weldid[m.body("scissors").id] != 0
    j = m.joint("scissors:hinge")
    assert m.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[j.id]
    np.testing.assert_allclose(m.jnt_range[j.id], SCISSORS_RANGE)
    assert m.dof_damping[m.jnt_dofadr[j.id]] > 0 and m.dof_frictionloss[m.jnt_dofadr[j.id]] > 0
    geoms = [g for g in range(m.ngeom) if m.geom(g).name.startswith("scissors")]
    assert len(geoms) == 12 and {int(m.geom_type[g]) for g in geoms} == {int(mujoco.mjtGeom.mjGEOM_BOX)}
    assert task.joint_angles(env.state.qpos)[0, 0] == SCISSORS_START
    # The ring points at every placed angle: ring 0 fixed on +y, ring 1 swung clockwise by q + 0.597.
    for q in (SCISSORS_START, -0.3, 0.4):
        _placed(env, [q], near=False)
        pts = task.points(env.state.sensordata)[0]
        np.testing.assert_allclose(pts[0, :2], [0.14, 0.05], atol=1e-9)
        np.testing.assert_allclose(pts[1, :2], scissors_point1(a(q)), atol=1e-9)
        np.testing.assert_allclose(pts[:, 2], SCISSORS_POS[2] + 0.004, atol=1e-9)
    assert pts[1, 1] < -0.13, "open, ring 1 has swung out to -y"
    # At zero action the scissors lie still and stay closed for a whole episode.
    env.reset()
    for t in range(env.episode_length):
        _, _, done, info = env.step(np.zeros((1, 52)))
        assert done[0] == (t == env.episode_length - 1)
    np.testing.assert_allclose(task.object_root_pose(info["qpos"])[0][0], SCISSORS_POS, atol=2e-3)
    assert task.joint_angles(info["qpos"])[0, 0] == pytest.approx(SCISSORS_START, abs=2e-3)
    env.close()


def test_scissors_observation_layout_and_placed_angles() -> None:
    env = sim.make("Scissors", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    obs, _, _, info = env.step(np.full((1, 52), -0.05))
    np.testing.assert_allclose(obs[0, 173:199], -0.05, atol=1e-6)
    pos, quat = task.object_root_pose(info["qpos"])
    np.testing.assert_allclose(obs[0, 398:405], np.concatenate([pos[0], quat[0, [1, 2, 3, 0]]]), atol=1e-6)
    np.testing.assert_allclose(obs[0, 411:417], task.points(env.state.sensordata)[0].ravel(), atol=1e-6)
    for q, success in ((SCISSORS_START, False), (-0.31, False), (-0.29, True), (0.4, True)):
        _placed(env, [q])
        fd = task.finger_distances(env.state, task.points(env.state.sensordata))[0]
        assert np.all(fd < 0.7), fd
        res = task.evaluate(env.state)
        assert res.success[0] == success and res.score[0] == float(success) and not res.terminated[0], q
        assert res.reward[0] == pytest.approx(2 + 5 * (0.59 + q) - fd.sum(), rel=1e-6), q
    # Hands back at their start: the opening term is gated off, whatever the angle.
    env.reset()
    _placed(env, [0.4], near=False)
    res = task.evaluate(env.state)
    fd = task.finger_distances(env.state, task.points(env.state.sensordata))[0]
    assert np.all(fd > 1.0) and res.reward[0] == pytest.approx(2 - fd.sum()) and res.success[0]
    env.close()


def test_opening_the_scissors_with_both_hands_near_raises_the_reward() -> None:
    env = sim.make("Scissors", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    rs = [float(task.evaluate(env.state).reward[0])]
    for q in np.linspace(SCISSORS_START, 0.4, 6):
        _placed(env, [float(q)])  # the hands follow the rings
        rs.append(float(task.evaluate(env.state).reward[0]))
    assert rs[1] > rs[0] + 1.0, "bringing the hands to the rings"
    assert np.all(np.diff(rs[1:]) > 0.8), rs  # 5 * 0.198 rad per step, fd unchanged
    env.close()


def test_scissors_reset_when_a_hand_leaves_and_come_back_closed() -> None:
    env = sim.make("Scissors", num_envs=2, seed=0)
    task = _task(env)
    qpos = _placed(env, [0.0], near=False)
    base = task.base_qadr[1]
    assert base is not None
    qpos[base[0]] += 0.3
    env.set_state([0], qpos)
    assert task.finger_distances(env.state, task.points(env.state.sensordata))[0, 1] >= 1.75
    _, _, done, info = env.step(np.zeros((2, 52)))
    np.testing.assert_array_equal(done, [True, False])
    assert not info["truncated"][0] and info["success"][0]
    assert task.joint_angles(env.state.qpos)[0, 0] == SCISSORS_START, "reset closes the blades"
    # The fork's up_rew < -0.5 reset is unreachable inside the hinge's range (up_rew >= -0.035).
    fd = np.zeros((1, 2))
    assert not task._free_terminated(fd, a([[SCISSORS_RANGE[0]]]))[0]
    assert task._free_terminated(fd, a([[-0.7]]))[0], "below -0.69 it would fire"
    env.close()


def test_scripted_poke_and_pull_opens_the_scissors() -> None:
    """Env 1: both hands, fingers straight and tilted 0.5 rad down, come over their rings and go
    down into them (tips 0.004 m above the ring tops); from step 45 hand 1's tips track 0.05 m
    beyond its ring point along −y while hand 0 holds its ring. Env 0 holds still."""
    env = sim.make("Scissors", num_envs=2, seed=0)
    task = _task(env)
    ix = task.index
    straight = -(ix.finger_hi + ix.finger_lo) / (ix.finger_hi - ix.finger_lo)
    pts0 = task.points(env.state.sensordata)[1]
    base0 = [env.state.qpos[1, task.base_qadr[h][:3]].copy() for h in range(2)]  # type: ignore[index]
    rs, qs = [], []
    for step in range(100):
        action = np.zeros((2, 52))
        tips = task.fingertip_points(env.state.sensordata)[1, :, :4].mean(axis=1)
        now = task.points(env.state.sensordata)[1]
        for h in range(2):
            target = pts0[h].copy()
            target[2] += 0.06 if step < 25 else 0.003
            if step >= 45 and h == 1:
                target[:2] = now[h, :2] - a([0.0, 0.05])
            cur = env.state.qpos[1, task.base_qadr[h][:3]] - base0[h]  # type: ignore[index]
            action[1, 26 * h : 26 * h + 3] = np.clip((cur + target - tips[h]) / task.base_reach, -1, 1)
            action[1, 26 * h + 4] = -1.0
            action[1, 26 * h + 6 : 26 * h + 26] = straight[h]
        _, reward, done, info = env.step(action)
        assert not done.any(), step
        rs.append(reward)
        qs.append(task.joint_angles(info["qpos"])[:, 0])
    q = a(qs)
    assert info["success"].tolist() == [False, True]
    assert q[:, 1].max() > -0.3 and np.all(np.abs(q[:, 0] - SCISSORS_START) < 2e-3)
    assert max(r[1] for r in rs[45:]) > rs[44][1] + 1.0 > rs[-1][0] + 1.0, (rs[44], max(r[1] for r in rs))
    env.close()
