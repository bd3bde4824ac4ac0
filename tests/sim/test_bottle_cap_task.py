"""BottleCap: the reward, success and reset formulas against hand-computed cases, the bottle with its
threaded cap (slide + hinge) in qpos and the observation layout, placed cap states, the grasp that
holds the bottle through an episode, resets, a twist that lifts the cap through the thread, a frame."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim import rewards
from sim.articulated import BOTTLE_CAP_POINT, BOTTLE_RANGE, BOTTLE_THREAD
from sim.hands import FINGER_ACTUATORS
from sim.registry import SEEN_TASKS
from sim.tasks.free_articulated import BOTTLE_GRASP, BOTTLE_POS, BottleCap
from sim.vec import VecEnv

a = np.array

# --------------------------------------------------------------------- formulas (sim/rewards.py)


def test_bottle_cap_reward_success_and_reset_hand_cases() -> None:
    # Closed, hand 0 far (fd 0.86), the bottle 0.03 from the left palm: 2 - 0.86 - 0.03.
    assert rewards.bottle_cap_reward(a(0.86), a(0.03), a(0.0)) == pytest.approx(1.11)
    # Lifted 0.03 m with hand 0 near (fd 0.25): 30 * 0.03 = 0.9 on top.
    assert rewards.bottle_cap_reward(a(0.25), a(0.03), a(0.03)) == pytest.approx(2 - 0.28 + 0.9)
    # The gate is inclusive at fd 0.3 and shut above it.
    assert rewards.bottle_cap_reward(a(0.3), a(0.0), a(0.064)) == pytest.approx(1.7 + 1.92)
    assert rewards.bottle_cap_reward(a(0.3001), a(0.0), a(0.064)) == pytest.approx(1.6999)
    np.testing.assert_array_equal(
        rewards.bottle_cap_success(a([0.0, 0.029, 0.03, 0.0301, 0.064])), [0, 0, 0, 1, 1]
    )
    # Reset: cap z <= 0.5, right palm >= 0.5 from the cap, left palm >= 0.2 from the bottle.
    z, d_r, d_l = a([0.6, 0.5, 0.6, 0.6, 0.6, 0.501]), a([0.1, 0.1, 0.5, 0.499, 0.1, 0.1]), a([0.03] * 6)
    d_l[4] = 0.2
    np.testing.assert_array_equal(rewards.bottle_cap_reset(z, d_r, d_l), [0, 1, 1, 0, 1, 0])


# --------------------------------------------------------------------- helpers


def _task(env: VecEnv) -> BottleCap:
    assert isinstance(env.task, BottleCap)
    return env.task


def _axis(task: BottleCap, env: VecEnv, i: int = 0) -> np.ndarray:
    bottle, cap, _ = task.bottle_points(env.state)
    return (cap[i] - bottle[i]) / BOTTLE_CAP_POINT


def _with_cap(env: VecEnv, lift: float, qpos: np.ndarray | None = None) -> np.ndarray:
    """Env 0's qpos (or ``qpos``) with the cap lifted ``lift`` m and turned to match the thread."""
    task = _task(env)
    q = (env.state.qpos[0] if qpos is None else qpos).copy()
    q[task.joint_qadr] = [lift, lift / BOTTLE_THREAD]
    env.set_state([0], q)
    return q


PINCH = {
    "THJ4": 1.0, "THJ3": 1.2, "THJ1": 0.5, "THJ0": -1.2,
    **{f"{f}FJ{j}": v for f in "FMRL" for j, v in ((2, 0.9), (1, 1.0), (0, 1.142))},
}  # fmt: skip
"""Hand 0's fingers curled towards the opposed thumb: the five tips' distances to their mean sum to ~0.1 m."""


def _hand0_at_cap(env: VecEnv, radial: float = 0.045) -> tuple[np.ndarray, np.ndarray]:
    """Env 0's qpos with hand 0's fingers in `PINCH` and its base slid so that their mean tip is
    ``radial`` m from the cap point towards −y (square to the bottle's axis, hand 0's side), and the
    action that holds that pose (hand 1 as `BottleCap.hold_action`)."""
    task, m = _task(env), env.model
    qpos = env.state.qpos[0].copy()
    for j, v in PINCH.items():
        qpos[m.jnt_qposadr[m.joint(f"R/robot0:{j}").id]] = v
    env.set_state([0], qpos)
    _, cap, _ = task.bottle_points(env.state)
    tips = task.fingertip_points(env.state.sensordata)[0, 0]
    base = task.base_qadr[0]
    assert base is not None
    qpos[base[:3]] += cap[0] + a([0.0, -radial, 0.0]) - tips.mean(axis=0)
    env.set_state([0], qpos)
    action = task.hold_action()
    lo, hi = task.index.finger_lo[0], task.index.finger_hi[0]
    for k, name in enumerate(FINGER_ACTUATORS):
        if name[2:] in PINCH:
            action[task._finger_cols[0][k]] = (2 * PINCH[name[2:]] - hi[k] - lo[k]) / (hi[k] - lo[k])
    action[:3] = (qpos[base[:3]] - m.qpos0[base[:3]]) / task.base_reach
    assert np.all(np.abs(action) <= 1.0)
    return qpos, action


def _expected(task: BottleCap, env: VecEnv) -> tuple[float, bool, float]:
    """Reward, success and ``fd_cap`` of env 0 from the formula, computed here from the points."""
    st = env.state
    bottle = st.qpos[0, task.root_qadr : task.root_qadr + 3]
    cap, cap_up = task.points(st.sensordata)[0]
    fd = float(np.linalg.norm(task.fingertip_points(st.sensordata)[0, 0] - cap, axis=-1).sum())
    d_l = float(np.linalg.norm(task.palm_points(st.sensordata)[0, 1] - bottle))
    lift = float(np.linalg.norm(cap_up - bottle))
    return 2 - fd - d_l + (fd <= 0.3) * 30 * lift, lift > 0.03, fd


# --------------------------------------------------------------------- the object


def test_bottle_is_loose_with_a_threaded_cap_in_qpos() -> None:
    assert "BottleCap" in SEEN_TASKS
    env = sim.make("BottleCap", num_envs=1, seed=0)
    m, task = env.model, _task(env)
    assert (env.obs_dim, env.act_dim, env.episode_length) == (420, 52, 125)
    assert m.body_weldid[m.body("bottle").id] != 0
    assert m.jnt_type[m.joint("bottle:joint").id] == mujoco.mjtJoint.mjJNT_FREE
    slide, hinge = m.joint("bottle:slide"), m.joint("bottle:hinge")
    assert m.jnt_type[slide.id] == mujoco.mjtJoint.mjJNT_SLIDE and m.jnt_limited[slide.id]
    np.testing.assert_allclose(m.jnt_range[slide.id], [0.0, BOTTLE_RANGE])
    assert m.jnt_type[hinge.id] == mujoco.mjtJoint.mjJNT_HINGE and not m.jnt_limited[hinge.id]
    assert m.jnt_bodyid[slide.id] == m.jnt_bodyid[hinge.id] == m.body("bottle:cap").id
    eq = m.equality("bottle:thread")
    assert m.eq_type[eq.id] == mujoco.mjtEq.mjEQ_JOINT and m.eq_active0[eq.id]
    assert (m.eq_obj1id[eq.id], m.eq_obj2id[eq.id]) == (slide.id, hinge.id)
    np.testing.assert_allclose(m.eq_data[eq.id, :2], [0.0, BOTTLE_THREAD])
    assert m.opt.gravity[2] < 0 and m.body_gravcomp[m.body("bottle").id] == 0
    for g in ("bottle:body", "bottle:neck", "bottle:cap"):
        assert m.geom_type[m.geom(g).id] == mujoco.mjtGeom.mjGEOM_CYLINDER
    # Closed: cap_up is the bottle's root, the cap point 0.15 m up the axis (up and towards -x).
    bottle, cap, cap_up = (p[0] for p in task.bottle_points(env.state))
    np.testing.assert_allclose(bottle, BOTTLE_POS)
    np.testing.assert_allclose(cap_up, bottle, atol=1e-12)
    axis = _axis(task, env)
    np.testing.assert_allclose(axis, [-math.sin(0.7), 0.0, math.cos(0.7)], atol=1e-3)
    # Hand 1's palm: the bottle lies on it, its axis square to the palm's normal and fingers.
    palm = env.model.body("L/robot0:palm").id
    d = mujoco.MjData(m)
    d.qpos[:] = env.state.qpos[0]
    mujoco.mj_kinematics(m, d)
    rot = d.xmat[palm].reshape(3, 3)
    assert abs(axis @ rot[:, 1]) < 0.01 and abs(axis @ rot[:, 2]) < 0.01
    assert np.linalg.norm(task.palm_points(env.state.sensordata)[0, 1] - bottle) < 0.04
    # Reset grasp: hand 1's fingers at BOTTLE_GRASP, hand 0's open.
    for j, v in BOTTLE_GRASP.items():
        assert env.state.qpos[0, m.jnt_qposadr[m.joint(f"L/robot0:{j}").id]] == v
        assert env.state.qpos[0, m.jnt_qposadr[m.joint(f"R/robot0:{j}").id]] == 0.0
    # A stored qpos reproduces a lifted cap: cap_up moves up the axis by the slide.
    _with_cap(env, 0.04)
    bottle, cap, cap_up = (p[0] for p in task.bottle_points(env.state))
    np.testing.assert_allclose(cap_up - bottle, 0.04 * axis, atol=1e-9)
    (
        np.testing.assert_allclose(cap - bottle, BOTTLE_CAP_POINT * axis, atol=1e-9),
        "the cap point is the bottle's",
    )
    env.close()


def test_observation_layout() -> None:
    env = sim.make("BottleCap", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    _with_cap(env, 0.01)
    obs, _, _, info = env.step(np.full((1, 52), 0.05))
    assert obs.shape == (1, 420)
    np.testing.assert_allclose(obs[0, 372:398], 0.05, atol=1e-6)  # hand 1's last actions
    pos, quat = task.object_root_pose(info["qpos"])
    np.testing.assert_allclose(obs[0, 398:405], np.concatenate([pos[0], quat[0, [1, 2, 3, 0]]]), atol=1e-6)
    v = task.root_vadr
    np.testing.assert_allclose(obs[0, 405:408], info["qvel"][0, v : v + 3], atol=1e-6)
    np.testing.assert_allclose(obs[0, 411:414], pos[0], atol=1e-6)  # the bottle point: its root
    bottle, cap, cap_up = task.bottle_points(env.state)
    np.testing.assert_allclose(obs[0, 414:417], cap[0], atol=1e-6)
    np.testing.assert_allclose(obs[0, 417:420], cap_up[0], atol=1e-6)
    assert np.linalg.norm(obs[0, 417:420] - obs[0, 411:414]) == pytest.approx(0.01, abs=2e-3)
    env.close()


# --------------------------------------------------------------------- holding the bottle


@pytest.mark.parametrize("hold", ["hold_action", "zero"])
def test_the_left_hand_holds_the_bottle_for_a_whole_episode(hold: str) -> None:
    """Under the action that holds the reset grasp (and under zero action, the fingers' targets then
    mid-range) the bottle stays within 0.2 m of hand 1's palm point for all 125 steps."""
    env = sim.make("BottleCap", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    action = task.hold_action()[None] if hold == "hold_action" else np.zeros((1, 52))
    if hold == "hold_action":
        grasp = [k for k, name in enumerate(FINGER_ACTUATORS) if name[2:] in BOTTLE_GRASP]
        targets = task.actions_to_ctrl(action)[0, task.index.finger_act[1, grasp]]
        np.testing.assert_allclose(targets, [BOTTLE_GRASP[FINGER_ACTUATORS[k][2:]] for k in grasp])
    d_ls = []
    for t in range(env.episode_length):
        _, reward, done, info = env.step(action)
        bottle = info["qpos"][0, task.root_qadr : task.root_qadr + 3]
        d_ls.append(float(np.linalg.norm(task.palm_points(env.state.sensordata)[0, 1] - bottle)))
        assert done[0] == (t == env.episode_length - 1), (t, d_ls[-1])
    assert max(d_ls) < 0.05, max(d_ls)
    assert info["truncated"][0] and not info["success"][0] and float(reward[0]) > 1.0
    assert abs(task.joint_angles(info["qpos"])[0, 0]) < 1e-3, "the cap stays closed"
    bottle = info["qpos"][0, task.root_qadr : task.root_qadr + 3]
    assert np.linalg.norm(bottle - np.array(BOTTLE_POS)) < 0.05, "and the bottle near where it was"
    env.close()


# --------------------------------------------------------------------- success, reward, resets


def test_placed_cap_is_success_with_the_hand_computed_reward_and_latched() -> None:
    env = sim.make("BottleCap", num_envs=1, seed=0, autoreset=False)
    task = _task(env)
    res = task.evaluate(env.state)
    expected, ok, fd = _expected(task, env)
    assert fd > 0.3 and not ok and not res.success[0] and not res.terminated[0]
    assert res.reward[0] == pytest.approx(expected) and expected == pytest.approx(2 - fd - 0.0274, abs=0.01)
    qpos, _ = _hand0_at_cap(env)
    for lift, success in ((0.0, False), (0.029, False), (0.031, True), (BOTTLE_RANGE, True)):
        _with_cap(env, lift, qpos)
        res = task.evaluate(env.state)
        expected, ok, fd = _expected(task, env)
        assert fd <= 0.3 and ok == success and res.success[0] == success and res.score[0] == float(success)
        assert res.reward[0] == pytest.approx(expected, rel=1e-9) and not res.terminated[0], lift
    assert res.reward[0] > 3.0, "the gate open and the cap at the slide's end: 30 * 0.064 on top"
    # Hand 0 back at its start: the lift term is gated off, the success is not.
    env.reset()
    _with_cap(env, 0.04)
    res = task.evaluate(env.state)
    expected, _, fd = _expected(task, env)
    assert fd > 0.3 and res.success[0] and res.reward[0] == pytest.approx(expected) and expected < 1.2
    # Through the env: the lifted cap is this step's success; closed again, the latch holds.
    _, _, done, info = env.step(task.hold_action()[None])
    assert info["step_success"][0] and info["success"][0] and not done[0]
    assert task.joint_angles(info["qpos"])[0, 0] > 0.035, "a lifted cap stays up (hinge friction)"
    _with_cap(env, 0.0)
    _, _, _, info = env.step(task.hold_action()[None])
    assert info["success"][0] and not info["step_success"][0]
    env.close()


def test_resets_when_the_bottle_leaves_the_palm_the_cap_drops_or_hand_0_leaves() -> None:
    env = sim.make("BottleCap", num_envs=2, seed=0)
    task = _task(env)
    hold = np.tile(task.hold_action(), (2, 1))
    start = env.state.qpos[0].copy()
    a_ = task.root_qadr
    base = task.base_qadr[0]
    assert base is not None
    cases = {
        "bottle teleported 0.25 m from the left palm (along y, the cap still high)": (a_ + 1, 0.25),
        "bottle 0.12 m lower: the cap point below z 0.5, the palm still within 0.2 m": (a_ + 2, -0.12),
        "hand 0 pulled 0.4 m back along -y: its palm 0.5 m or more from the cap": (base[1], -0.4),
    }
    for why, (col, delta) in cases.items():
        qpos = start.copy()
        qpos[col] += delta
        env.set_state([0], qpos)
        bottle, cap, _ = task.bottle_points(env.state)
        palms = task.palm_points(env.state.sensordata)
        d_r, d_l = np.linalg.norm(palms[0, 0] - cap[0]), np.linalg.norm(palms[0, 1] - bottle[0])
        rules = [cap[0, 2] <= 0.5, d_r >= 0.5, d_l >= 0.2]
        assert sum(rules) == 1, (why, rules)
        assert task.evaluate(env.state).terminated.tolist() == [True, False], why
        _, _, done, info = env.step(hold)
        assert done.tolist() == [True, False] and not info["truncated"][0], why
        # the reset puts the bottle back in the grasp, closed, and hand 0 at its start
        np.testing.assert_array_equal(env.state.qpos[0], start)
    env.close()


# --------------------------------------------------------------------- solvability


def test_twisting_the_cap_lifts_it_through_the_thread_and_raises_the_reward() -> None:
    """Hand 0's curled fingers 0.045 m beside the cap (fd ≤ 0.3: the lift term's gate open), hand 1
    holding; a torque of 0.03 N·m about the bottle's axis on the cap (``xfrc_applied``) for 20 steps
    turns it counter-clockwise seen from above, and the thread lifts it 0.02 m per radian."""
    env = sim.make("BottleCap", num_envs=1, seed=0, autoreset=False)
    task, m = _task(env), env.model
    qpos, action = _hand0_at_cap(env)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.ctrl[:] = task.actions_to_ctrl(action[None])[0]
    cap_body, bottle_body = m.body("bottle:cap").id, m.body("bottle").id
    r0 = float(task.evaluate(env.state).reward[0])
    rs, lifts, turns, d_ls = [], [], [], []
    for step in range(40):
        mujoco.mj_forward(m, d)
        d.xfrc_applied[cap_body, 3:] = 0.03 * d.xmat[bottle_body].reshape(3, 3)[:, 2] if step < 20 else 0.0
        for _ in range(task.config.substeps):
            mujoco.mj_step(m, d)
        env.set_state([0], d.qpos.copy(), d.qvel.copy())
        res = task.evaluate(env.state)
        assert not res.terminated[0], step
        expected, ok, _ = _expected(task, env)
        assert res.reward[0] == pytest.approx(expected) and res.success[0] == ok
        rs.append(float(res.reward[0]))
        slide, hinge = task.joint_angles(env.state.qpos)[0]
        bottle, _, cap_up = task.bottle_points(env.state)
        lifts.append(float(np.linalg.norm(cap_up[0] - bottle[0])))
        turns.append(float(hinge))
        d_ls.append(float(np.linalg.norm(task.palm_points(env.state.sensordata)[0, 1] - bottle[0])))
    lifts_, turns_ = a(lifts), a(turns)
    assert lifts_[12] > 0.03 and np.all(np.diff(lifts_[:18]) > 0), lifts
    np.testing.assert_allclose(lifts_[:15], BOTTLE_THREAD * turns_[:15], atol=2e-3)  # the thread holds
    assert lifts_[-1] == pytest.approx(BOTTLE_RANGE, abs=2e-3), "held at the slide's end"
    assert max(d_ls) < 0.05, "hand 1 still holds the bottle"
    assert max(rs[:20]) > r0 + 1.2 and rs[12] > r0 + 0.9, (r0, rs)  # 30 * lift while fd <= 0.3
    env.close()


def test_the_thread_couples_lift_and_twist_without_hands() -> None:
    """The bottle pinned where hand 1 holds it, the hands at the hold action: turning lifts the cap
    0.02 m/rad; a 0.2 N pull along the axis (below the hinge friction's 0.25 N through the thread)
    barely moves it, a 0.5 N pull lifts it, turning it by the thread; a lifted cap stays up."""
    env = sim.make("BottleCap", num_envs=1, seed=0)
    task, m = _task(env), env.model
    slide, hinge = (int(m.jnt_dofadr[m.joint(n).id]) for n in ("bottle:slide", "bottle:hinge"))
    d = mujoco.MjData(m)
    hold = task.actions_to_ctrl(task.hold_action()[None])[0]

    def run(torque: float, force: float, lift: float, steps: int) -> tuple[float, float]:
        mujoco.mj_resetData(m, d)
        d.qpos[:] = env.state.qpos[0]
        d.qpos[task.joint_qadr] = [lift, lift / BOTTLE_THREAD]
        d.ctrl[:] = hold
        root = d.qpos[task.root_qadr : task.root_qadr + 7].copy()
        for _ in range(steps):
            d.qpos[task.root_qadr : task.root_qadr + 7] = root
            d.qvel[task.root_vadr : task.root_vadr + 6] = 0.0
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[hinge], d.qfrc_applied[slide] = torque, force
            mujoco.mj_step(m, d)
        return float(d.qpos[task.joint_qadr[0]]), float(d.qpos[task.joint_qadr[1]])

    s, h = run(0.01, 0.0, 0.0, 60)
    assert 0.005 < s < BOTTLE_RANGE and s == pytest.approx(BOTTLE_THREAD * h, abs=2e-3)
    s, h = run(0.0, 0.2, 0.0, 120)
    assert s < 0.003 and s == pytest.approx(BOTTLE_THREAD * h, abs=1e-3)
    s, h = run(0.0, 0.5, 0.0, 120)
    assert s > 0.01 and s == pytest.approx(BOTTLE_THREAD * h, abs=2e-3)
    s, h = run(0.0, 0.0, 0.03, 120)
    assert s == pytest.approx(0.03, abs=3e-3)
    env.close()


def test_a_frame_renders_both_hands_and_the_bottle() -> None:
    env = gym.make(sim.gym_id("BottleCap"), render_mode="rgb_array", width=160, height=120)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert not [str(w.message) for w in caught if "gymnasium" in w.filename]
        env.reset(seed=0)
        frame = env.render()
        assert isinstance(frame, np.ndarray)
        assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8 and frame.std() > 10
        red = (frame[..., 0] > 150) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
        assert red.sum() > 5, "the red cap is in the picture"
    finally:
        env.close()


def test_hand_0_reaching_for_the_cap_raises_the_reward() -> None:
    """A scripted hand motion: hand 0's base moves 0.05 m down and 0.05 m along -x, its fingertips
    closing on the cap (the ``-fd_cap`` term); measured 1.28 held against 1.59 reaching, steps 20-30.
    The twist itself is shown with an applied torque above."""
    env = sim.make("BottleCap", num_envs=2, seed=0)
    env.set_state([1], env.state.qpos[0])  # both from the same start
    action = np.zeros((2, 52))
    action[1, [0, 2]] = -0.05 / 0.3
    late = []
    for t in range(30):
        _, reward, done, _ = env.step(action)
        assert not done.any()
        if t >= 20:
            late.append(reward)
    hold, reach = np.mean(late, axis=0)
    assert reach > hold + 0.2, (hold, reach)
    env.close()
