"""The articulated tasks (Switch and the four door tasks): reward and success formulas against
hand-computed cases, the hinged objects and observation layouts, placed hinge angles, resets, and
scripted motions that solve them."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

import sim
from sim import rewards
from sim.articulated import SWITCH_LEVER, SWITCH_RANGE, switch_point_height
from sim.hands import HAND_PIVOT
from sim.rotations import quat_rotate
from sim.tasks.articulated import SWITCH_POS, ArticulatedTask, DoorTask
from sim.vec import VecEnv

a = np.array
PRESSED_DROP = SWITCH_LEVER * math.sin(SWITCH_RANGE)
"""How far a switch's button point sinks from rest to the hinge limit (0.0371 m)."""

# --------------------------------------------------------------------- formulas (sim/rewards.py)


def test_switch_reward_hand_cases() -> None:
    # At rest both points at z 0.70: the press term is 0, only the fingertip terms count.
    assert rewards.switch_reward(a(0.6), a(0.7), a(0.7), a(0.7)) == pytest.approx(2 - 1.3)
    # Both pressed 0.0371 m: 50 * 0.0742 = 3.71 on top.
    z = 0.7 - PRESSED_DROP
    assert rewards.switch_reward(a(0.3), a(0.3), a(z), a(z)) == pytest.approx(1.4 + 3.71, abs=1e-3)
    # Raised above rest the press term is negative (the fork's raw formula).
    assert rewards.switch_reward(a(0.0), a(0.0), a(0.71), a(0.71)) == pytest.approx(2 - 1.0)
    # Success: the summed drop must exceed 0.05 (strictly).
    drops = a([0.0, 0.037, 0.0499, 0.0501, 0.0742])
    np.testing.assert_array_equal(rewards.switch_success(a(0.7), 0.7 - drops), [0, 0, 0, 1, 1])
    np.testing.assert_allclose(rewards.switch_press(a(0.68), a(0.69)), 0.03)


# --------------------------------------------------------------------- the objects and observations


def _set_angles(env: VecEnv, angles: list[float]) -> np.ndarray:
    """Env 0's qpos with the object's hinges at ``angles`` (sensors recomputed by `set_state`)."""
    task = env.task
    assert isinstance(task, ArticulatedTask)
    qpos = env.state.qpos[0].copy()
    qpos[task.joint_qadr] = angles
    env.set_state([0], qpos)
    return qpos


def test_switch_scene_is_primitive_with_hinges_in_qpos() -> None:
    env = sim.make("Switch", num_envs=1, seed=0, autoreset=False)
    m, task = env.model, env.task
    assert isinstance(task, ArticulatedTask)
    for k, pos in enumerate(SWITCH_POS):
        base, button = m.body(f"switch{k}"), m.body(f"switch{k}:button")
        assert m.body_weldid[base.id] == 0, "the base is welded to the world"
        j = m.joint(f"switch{k}:hinge")
        assert m.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[j.id]
        np.testing.assert_allclose(m.jnt_range[j.id], [0.0, SWITCH_RANGE])
        assert m.dof_damping[m.jnt_dofadr[j.id]] > 0 and m.dof_frictionloss[m.jnt_dofadr[j.id]] > 0
        assert m.jnt_bodyid[j.id] == button.id
        np.testing.assert_allclose(m.body_pos[base.id], pos)
    for g in range(m.ngeom):
        if m.geom(g).name.startswith("switch"):
            assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    assert m.geom("table").size[2] * 2 == pytest.approx(0.55)
    # At rest the points sit at z 0.70, so the fork's 1.4 − (zR + zL) is 0.
    pts = task.points(env.state.sensordata)[0]
    np.testing.assert_allclose(pts[:, 2], 0.7, atol=1e-9)
    np.testing.assert_allclose(pts[:, 1], [0.2, -0.2], atol=1e-9)
    # The stored qpos reproduces the pressed switch: the sensors follow the hinge angles.
    _set_angles(env, [SWITCH_RANGE, 0.2])
    pts = task.points(env.state.sensordata)[0]
    np.testing.assert_allclose(pts[:, 2], 0.65 + switch_point_height(a([SWITCH_RANGE, 0.2])), atol=1e-9)
    assert pts[0, 2] == pytest.approx(0.7 - PRESSED_DROP)
    env.close()


def test_switch_observation_layout() -> None:
    env = sim.make("Switch", num_envs=1, seed=0, autoreset=False)
    _set_angles(env, [0.3, 0.1])
    obs, _, _, info = env.step(np.full((1, 52), 0.05))
    np.testing.assert_allclose(obs[0, 372:398], 0.05, atol=1e-6)  # hand 1's last actions
    np.testing.assert_allclose(obs[0, 398:411], [0.0, 0.2, 0.65, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0], atol=1e-6)
    pts = env.task.points(env.state.sensordata)[0]  # type: ignore[attr-defined]
    np.testing.assert_allclose(obs[0, 411:417], pts.ravel(), atol=1e-6)
    assert pts[0, 2] < pts[1, 2] < 0.7, "switch 0 is pressed further"
    env.close()


# --------------------------------------------------------------------- placed states and resets


def test_switch_pressed_to_the_limit_is_success_and_at_rest_is_not() -> None:
    env = sim.make("Switch", num_envs=1, seed=0, autoreset=False)
    task = env.task
    assert isinstance(task, ArticulatedTask)
    tips = task.fingertip_points(env.state.sensordata)
    res = task.evaluate(env.state)
    fd = [rewards.fingertip_distance(tips[:, h], task.points(env.state.sensordata)[:, h]) for h in range(2)]
    assert not res.success[0] and not res.terminated[0]
    assert res.reward[0] == pytest.approx(2 - fd[0][0] - fd[1][0])
    cases = [
        ([SWITCH_RANGE, SWITCH_RANGE], True),
        ([SWITCH_RANGE, 0.0], False),  # one switch alone sinks 0.037 < 0.05
        ([0.5 * SWITCH_RANGE, 0.5 * SWITCH_RANGE], False),
        ([0.45, 0.45], True),
    ]
    for angles, success in cases:
        _set_angles(env, angles)
        res = task.evaluate(env.state)
        z = 0.65 + switch_point_height(a(angles))
        assert res.success[0] == success and res.score[0] == float(success), angles
        pts = task.points(env.state.sensordata)
        fd = [rewards.fingertip_distance(tips[:, h], pts[:, h])[0] for h in range(2)]
        assert res.reward[0] == pytest.approx(2 - fd[0] - fd[1] + 50 * (1.4 - z.sum()), rel=1e-6)
    # Through the env: the pressed state is this step's success and stays latched after release.
    _set_angles(env, [SWITCH_RANGE, SWITCH_RANGE])
    _, _, done, info = env.step(np.zeros((1, 52)))
    assert info["step_success"][0] and info["success"][0] and not done[0]
    np.testing.assert_allclose(task.joint_angles(info["qpos"])[0], SWITCH_RANGE, atol=1e-3)
    _set_angles(env, [0.0, 0.0])
    _, _, _, info = env.step(np.zeros((1, 52)))
    assert info["success"][0] and not info["step_success"][0]
    env.close()


def test_switch_rests_and_resets_on_time_out_only_with_the_buttons_back_up() -> None:
    env = sim.make("Switch", num_envs=1, seed=0)
    task = env.task
    assert isinstance(task, ArticulatedTask)
    _set_angles(env, [0.4, 0.4])
    for t in range(env.episode_length):
        _, _, done, info = env.step(np.zeros((1, 52)))
        assert done[0] == (t == env.episode_length - 1)
        np.testing.assert_allclose(task.joint_angles(info["qpos"])[0], 0.4, atol=1e-4)  # it stays put
    assert info["truncated"][0]
    np.testing.assert_array_equal(task.joint_angles(env.state.qpos)[0], [0.0, 0.0])
    env.close()


# --------------------------------------------------------------------- scripted motions


def test_scripted_press_solves_switch() -> None:
    """Both bases go 0.11 m forward (−x, the curled fingers over the levers) and 0.17 m down over 60
    steps: the fingers press both buttons to their limits."""
    env = sim.make("Switch", num_envs=2, seed=0)
    task = env.task
    assert isinstance(task, ArticulatedTask)
    action = np.zeros((2, 52))
    rs = []
    for t in range(90):
        dz = -min(0.17, max(0, t - 10) * 0.17 / 60)
        for h in (0, 26):
            action[1, h : h + 3] = a([-0.11, 0.0, dz]) / task.base_reach
        _, reward, done, info = env.step(action)
        assert not done.any()
        rs.append(reward)
    hold, press = rs[-1]
    assert hold == pytest.approx(0.63, abs=0.05) and press > 5.0 > hold + 4.0, (hold, press)
    assert info["success"].tolist() == [False, True]
    np.testing.assert_allclose(task.joint_angles(info["qpos"])[1], SWITCH_RANGE, atol=0.01)
    np.testing.assert_array_equal(task.joint_angles(info["qpos"])[0], [0.0, 0.0])
    assert rs[25][1] < rs[35][1] < rs[45][1], "the reward rises while the buttons go down"
    env.close()


# --------------------------------------------------------------------- the door tasks

DOORS = ("DoorOpenOutward", "DoorOpenInward", "DoorCloseInward", "DoorCloseOutward")
CLOSING = ("DoorCloseInward", "DoorCloseOutward")
OPEN = 0.5 * math.pi
SUCCESS_AT = {  # both leaves at 0, 1.2 rad, π/2: |yR − yL| is 0.02, 0.44 / 0.59 (out / in), 0.72 / 0.88
    "DoorOpenOutward": {0.0: False, 1.2: False, OPEN: True},
    "DoorOpenInward": {0.0: False, 1.2: True, OPEN: True},
    "DoorCloseInward": {0.0: True, 1.2: False, OPEN: False},
    "DoorCloseOutward": {0.0: True, 1.2: True, OPEN: False},
}


def handle_y(q: float, inward: bool) -> float:
    """Leaf 0's handle point y at angle ``q``: hinge at 0.4, point 0.39 along the leaf and 0.04 out
    on the hands' side, which faces away from the opening direction for an outward door."""
    return 0.4 - 0.39 * math.cos(q) + (0.04 if inward else -0.04) * math.sin(q)


def test_door_reward_hand_cases() -> None:
    # Closed, both hands on their handles (fd 0.3): open 2 - 0.6 + 2 * 0.02; the fork's inward x5.
    assert rewards.door_open_reward(a(0.3), a(0.3), a(0.01), a(-0.01)) == pytest.approx(1.44)
    assert rewards.door_open_reward(a(0.3), a(0.3), a(0.01), a(-0.01), scale=5.0) == pytest.approx(1.5)
    # Open outward (handles at y = ±0.36): 2 - 0.6 + 2 * 0.72; the gate is strict at fd 0.5.
    assert rewards.door_open_reward(a(0.3), a(0.3), a(0.36), a(-0.36)) == pytest.approx(2.84)
    assert rewards.door_open_reward(a(0.3), a(0.5), a(0.36), a(-0.36)) == pytest.approx(1.2)
    # Close: open inward (±0.44) 2 - 0.6 + (1 - 1.76); closed 2 - 0.6 + (1 - 0.04).
    assert rewards.door_close_reward(a(0.3), a(0.3), a(0.44), a(-0.44)) == pytest.approx(0.64)
    assert rewards.door_close_reward(a(0.3), a(0.3), a(0.01), a(-0.01)) == pytest.approx(2.36)
    # DoorCloseOutward's constant 6: open outward (±0.36) 6 - 1.0 + (1 - 1.44); closed 6 - 0.8 + 0.96;
    # a hand at fd 0.5 closes the gate.
    six = rewards.DOOR_CLOSE_OUTWARD_CONSTANT
    assert rewards.door_close_reward(a(0.5), a(0.5), a(0.36), a(-0.36), constant=six) == pytest.approx(5.0)
    assert rewards.door_close_reward(a(0.4), a(0.4), a(0.36), a(-0.36), constant=six) == pytest.approx(4.76)
    assert rewards.door_close_reward(a(0.4), a(0.4), a(0.01), a(-0.01), constant=six) == pytest.approx(6.16)
    dy = a([0.02, 0.49, 0.51, 0.88])
    np.testing.assert_array_equal(rewards.door_open_success(0.5 * dy, -0.5 * dy), [0, 0, 1, 1])
    np.testing.assert_array_equal(rewards.door_close_success(0.5 * dy, -0.5 * dy), [1, 1, 0, 0])


@pytest.mark.parametrize("task", DOORS)
def test_door_scene_layout_and_placed_angles(task: str) -> None:
    env = sim.make(task, num_envs=1, seed=0, autoreset=False)
    m, t = env.model, env.task
    assert isinstance(t, DoorTask)
    for k in range(2):
        j = m.joint(f"door:hinge{k}")
        assert m.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[j.id]
        np.testing.assert_allclose(m.jnt_range[j.id], [0.0, OPEN])
        assert m.dof_damping[m.jnt_dofadr[j.id]] > 0 and m.dof_frictionloss[m.jnt_dofadr[j.id]] > 0
    frame = m.body("door")
    assert m.body_weldid[frame.id] == 0
    np.testing.assert_allclose(m.body_quat[frame.id], [0, 0, 1, 0] if t.inward else [1, 0, 0, 0], atol=1e-9)
    door_geoms = [g for g in range(m.ngeom) if m.geom(g).name.startswith("door")]
    primitive = {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CAPSULE)}
    assert door_geoms and {int(m.geom_type[g]) for g in door_geoms} == primitive
    start = OPEN if task in CLOSING else 0.0
    np.testing.assert_array_equal(t.joint_angles(env.state.qpos)[0], [start, start])
    obs, _, _, _ = env.step(np.zeros((1, 52)))
    xyzw = [0, 1, 0, 0] if t.inward else [0, 0, 0, 1]
    np.testing.assert_allclose(obs[0, 398:411], [0, 0, 0.6, *xyzw, 0, 0, 0, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(obs[0, 411:417], t.points(env.state.sensordata)[0].ravel(), atol=1e-6)
    for q in (0.0, 1.2, OPEN):
        _set_angles(env, [q, q])
        tips, pts = t.fingertip_points(env.state.sensordata), t.points(env.state.sensordata)
        np.testing.assert_allclose(pts[0, :, 1], [handle_y(q, t.inward), -handle_y(q, t.inward)], atol=1e-9)
        np.testing.assert_allclose(pts[0, :, 2], 0.6, atol=1e-9)
        res = t.evaluate(env.state)
        fd = [rewards.fingertip_distance(tips[:, h], pts[:, h])[0] for h in range(2)]
        dy = 2 * handle_y(q, t.inward)
        gate = max(fd) < 0.5
        if task in CLOSING:
            c = 6 if task == "DoorCloseOutward" else 2
            expected, success = c - sum(fd) + gate * (1 - 2 * dy), dy < 0.5
        else:
            expected, success = 2 - sum(fd) + gate * (5 if t.inward else 2) * dy, dy > 0.5
        assert res.reward[0] == pytest.approx(expected, rel=1e-6), q
        assert res.success[0] == success == SUCCESS_AT[task][q], q
    env.close()


@pytest.mark.parametrize("task", DOORS)
def test_door_holds_still_and_resets_when_a_hand_leaves(task: str) -> None:
    env = sim.make(task, num_envs=2, seed=0)
    t = env.task
    assert isinstance(t, DoorTask)
    start = t.joint_angles(env.state.qpos).copy()
    for _ in range(60):
        _, _, done, info = env.step(np.zeros((2, 52)))
        assert not done.any()
    np.testing.assert_allclose(t.joint_angles(info["qpos"]), start, atol=1e-4)
    fd = t.finger_distances(env.state, t.points(env.state.sensordata))
    assert np.all(fd < 1.5) and np.all(fd > 0.3)
    qpos = env.state.qpos[0].copy()
    base = t.base_qadr[0]
    assert base is not None
    # hand 0 pulled back along x (0.3 m; DoorCloseOutward, reset at fd 3: 0.7 m): 5 fingertips
    # each that much further away
    qpos[base[0]] += 0.7 if task == "DoorCloseOutward" else 0.3
    env.set_state([0], qpos)
    assert t.finger_distances(env.state, t.points(env.state.sensordata))[0, 0] >= t.reset_fd
    _, _, done, info = env.step(np.zeros((2, 52)))
    np.testing.assert_array_equal(done, [True, False])
    assert not info["truncated"][0]
    env.close()


def _door_script(env: VecEnv, task: str, step: int, tips0: np.ndarray) -> np.ndarray:
    """Env 1's action at ``step``, ``tips0 [2, 2]`` the hands' mean finger-tip x-y at reset: the fingertips follow a point fixed in each leaf's frame along the
    leaf's arc (angle ramped over 120 steps), the base turned with the leaf (at most 0.5 rad)."""
    t = env.task
    assert isinstance(t, DoorTask)
    q0, q1 = {
        "DoorOpenOutward": (0.0, 1.4),
        "DoorOpenInward": (0.0, 1.45),
        "DoorCloseInward": (OPEN, 0.5),
        "DoorCloseOutward": (OPEN, 0.5),
    }[task]
    hold = 70 if task == "DoorOpenInward" else 40  # the pull first hooks the curled fingers behind the bars
    q = q0 + (q1 - q0) * min(1.0, max(0, step - hold) / 120)
    action = np.zeros(52)
    for h, s in ((0, 1.0), (1, -1.0)):
        if t.inward:  # the leaves open towards +x: along the leaf d, the handle face's normal n
            d, n = a([math.sin(q), -s * math.cos(q)]), a([math.cos(q), s * math.sin(q)])
        else:
            d, n = a([-math.sin(q), -s * math.cos(q)]), a([math.cos(q), -s * math.sin(q)])
        hinge = a([0.0, s * 0.4])
        if task == "DoorOpenInward":  # tips 0.015 behind the bar's axis, 0.03 beside it on the hinge side
            target = hinge + 0.39 * d + 0.04 * n - 0.015 * n - 0.03 * d
            turn = s * min(q, 0.5)
        elif task == "DoorCloseOutward":  # push the outer face (the handle's back) 0.3 m from the hinge
            target = hinge + 0.3 * d + 0.012 * n
            turn = 0.0
        else:  # push the handle face 0.3-0.34 m from the hinge, 0.012 m into the leaf
            target = hinge + (0.34 if task == "DoorOpenOutward" else 0.3) * d - 0.012 * n
            turn = 0.0
        hp = t.config.hands[h]
        pivot = (a(hp.pos) + quat_rotate(hp.mount_quat, HAND_PIVOT))[:2]
        rot = a([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
        tips = pivot + rot @ (tips0[h] - pivot)
        action[26 * h : 26 * h + 2] = np.clip((target - tips) / t.base_reach, -1.0, 1.0)
        action[26 * h + 5] = turn / 0.5
        if task == "DoorOpenInward":  # straight fingers, then the J1 joints curl around the bar
            fingers = action[26 * h + 6 : 26 * h + 26]
            fingers[[3, 6, 9, 13]] = -1.0 if step < 40 else 0.0
            fingers[[4, 7, 10, 14]] = -1.0 if step < 40 else 1.0
    return action


@pytest.mark.parametrize("task", DOORS)
def test_scripted_motion_solves_the_door_task(task: str) -> None:
    env = sim.make(task, num_envs=2, seed=0)
    t = env.task
    assert isinstance(t, DoorTask)
    tips0 = t.fingertip_points(env.state.sensordata)[0, :, :4, :2].mean(axis=1)  # the 4 fingers
    rs, angles = [], []
    for step in range(220):
        action = np.zeros((2, 52))
        action[1] = _door_script(env, task, step, tips0)
        _, reward, done, info = env.step(action)
        assert not done.any(), step
        rs.append(reward)
        angles.append(t.joint_angles(info["qpos"])[1])
    assert info["success"].tolist() == [False, True]
    hold, best = rs[-1][0], max(r[1] for r in rs)
    assert best > hold + 1.0, (hold, best)
    q = a(angles)
    if task in CLOSING:
        assert np.all(q[-1] < 1.0)
    else:
        assert np.all(q[-1] > 1.1) and np.all(np.diff(q[40:160, 0]) > -1e-3), "the leaves swing open"
    np.testing.assert_allclose(t.joint_angles(info["qpos"])[0], t.joint_angles(env.state.qpos)[0])
    env.close()
