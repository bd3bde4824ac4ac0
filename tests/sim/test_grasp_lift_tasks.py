"""GraspAndPlace, GraspAndPlaceEgg and LiftUnderarm: reward and success formulas against hand-computed
cases, scenes and observation layouts, placed states at the goals, resets, and scripted motions that
solve each task."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import sim
from sim import rewards
from sim import rotations as R
from sim.tasks.base import BatchState
from sim.tasks.grasp_and_place import BUCKET_POINT, EGG_QUAT, GraspAndPlace, GraspAndPlaceEgg
from sim.tasks.lift_underarm import POT_GOAL, POT_START, LiftUnderarm
from sim.vec import VecEnv

a = np.array
UP = a([0.0, 0.0, 1.0])
BUCKET = a(BUCKET_POINT)

# --------------------------------------------------------------------- formulas (sim/rewards.py)


def test_grasp_and_place_reward_hand_cases() -> None:
    # The start: block 0.4 m across and 0.025 m below the bucket point; fd_R 0.96, fd_L 1.07.
    block = a([0.0, -0.2, 0.625])
    dist = math.hypot(0.4, 0.025)
    rot = -5 * (0.025 / dist) ** 2
    expected = -0.48 - 0.535 + rot + (2 - 5 * dist) * (rot + 1) + 1.0
    got = rewards.grasp_and_place_reward(a(0.96), a(1.07), BUCKET, block, UP)
    assert got == pytest.approx(expected) and got == pytest.approx(-0.0383, abs=1e-4)
    # Held 0.05 m straight above the bucket point, fingertips close (both clamps at their maxima):
    # -0.25 - 0.2 + rot 5 + up (2 - 0.25) * 6 + upright 1 + grasp 50 * 0.075.
    above = BUCKET + a([0.0, 0.0, 0.05])
    assert rewards.grasp_and_place_reward(a(0.1), a(0.1), BUCKET, above, UP) == pytest.approx(19.8)
    # Lying on the bucket's floor, 0.015 m below the point: rot -5, up (2 - 0.075) * -4, grasp 0.5.
    inside = a([0.0, 0.2, 0.635])
    assert rewards.grasp_and_place_reward(a(0.1), a(0.1), BUCKET, inside, UP) == pytest.approx(-11.65)
    # The fingertip clamps: fd 2 gives the floor -0.75 each; a bucket on its side loses the upright 1.
    far = rewards.grasp_and_place_reward(a(2.0), a(2.0), BUCKET, above, UP)
    assert far == pytest.approx(19.8 + 0.45 - 1.5)
    side = rewards.grasp_and_place_reward(a(0.1), a(0.1), BUCKET, above, a([1.0, 0.0, 0.0]))
    assert side == pytest.approx(-0.45 + (2 - 0.25) + 3.75)  # rot 0, up (2 - 5d) * 1, upright 0
    np.testing.assert_array_equal(rewards.grasp_and_place_success(a([0.015, 0.19, 0.2, 0.4])), [1, 1, 0, 0])


def test_lift_underarm_reward_hand_cases() -> None:
    # The start: palms 0.139 m from the handles (gate closed), pot 0.4 m below its goal.
    assert rewards.lift_underarm_reward(a(0.139), a(0.139), a(0.4)) == pytest.approx(0.2 - 0.278)
    # Palms on the handles at the start: the lift term opens at 3 * (0.385 - 0.4).
    assert rewards.lift_underarm_reward(a(0.07), a(0.07), a(0.4)) == pytest.approx(0.06 - 0.045)
    # At the goal with the palms on the handles: 0.2 - 0.14 + 3 * 0.385.
    assert rewards.lift_underarm_reward(a(0.07), a(0.07), a(0.0)) == pytest.approx(1.215)
    # The gate is strict: one palm at 0.08 closes it.
    assert rewards.lift_underarm_reward(a(0.07), a(0.08), a(0.0)) == pytest.approx(0.05)
    np.testing.assert_array_equal(rewards.lift_underarm_success(a([0.0, 0.049, 0.05, 0.4])), [1, 1, 0, 0])


# --------------------------------------------------------------------- scenes and observations


@pytest.mark.parametrize("cls", [GraspAndPlace, GraspAndPlaceEgg])
def test_static_bucket_and_the_object_at_rest(cls: type) -> None:
    env = sim.make(cls.name, num_envs=1, seed=0)
    try:
        m = env.model
        bucket = m.body("bucket")
        assert m.body_weldid[bucket.id] == 0 and m.body_jntnum[bucket.id] == 0, "welded to the world"
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == bucket.id]
        assert len(geoms) == 5 and all(m.geom_type[g] == 6 and m.geom_conaffinity[g] == 1 for g in geoms)
        np.testing.assert_allclose(m.body_pos[bucket.id], BUCKET_POINT)
        assert m.geom("table").size[0] * 2 == pytest.approx(1.0)
        start = env.state.qpos[0, env.task.index.obj_pos_cols].copy()
        for _ in range(120):  # zero action: the object rests (the egg does not roll away)
            _, _, done, info = env.step(np.zeros((1, 52)))
            assert not done[0]
        np.testing.assert_allclose(info["qpos"][0, env.task.index.obj_pos_cols], start, atol=2e-3)
    finally:
        env.close()


@pytest.mark.parametrize("cls", [GraspAndPlace, GraspAndPlaceEgg])
def test_grasp_and_place_observation_layout(cls: type) -> None:
    env = sim.make(cls.name, num_envs=1, seed=0)
    obs, _, _, info = env.step(np.full((1, 52), 0.05))
    q, ix = info["qpos"][0], env.task.obj_qadr[0]
    xyzw = q[[ix + 4, ix + 5, ix + 6, ix + 3]]
    for start in (398, 411):  # the object's 13-column state, then its pose again
        np.testing.assert_allclose(obs[0, start : start + 3], q[ix : ix + 3], atol=1e-6)
        np.testing.assert_allclose(obs[0, start + 3 : start + 7], xyzw, atol=1e-6)
    np.testing.assert_allclose(obs[0, 418:425], [*BUCKET_POINT, 0, 0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(obs[0, 372:398], 0.05, atol=1e-6)
    if cls is GraspAndPlaceEgg:
        np.testing.assert_allclose(xyzw, R.wxyz_to_xyzw(a(EGG_QUAT)), atol=1e-3)
    env.close()


def test_lift_underarm_observation_layout_has_the_handle_points() -> None:
    env = sim.make("LiftUnderarm", num_envs=1, seed=0, autoreset=False)
    qpos = env.state.qpos[0].copy()
    ix, yaw = env.task.obj_qadr[0], 0.3
    qpos[ix + 3 : ix + 7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]  # turned 0.3 rad about z
    env.set_state([0], qpos)
    obs, _, _, info = env.step(np.zeros((1, 52)))
    pos = info["qpos"][0, ix : ix + 3]
    np.testing.assert_allclose(obs[0, 398:401], pos, atol=1e-6)
    right = pos + [-0.15 * math.sin(yaw), 0.15 * math.cos(yaw), 0.06]
    left = pos + [0.15 * math.sin(yaw), -0.15 * math.cos(yaw), 0.06]
    np.testing.assert_allclose(obs[0, 411:414], right, atol=2e-4)  # the pot settles by ~0.1 mm
    np.testing.assert_allclose(obs[0, 414:417], left, atol=2e-4)
    np.testing.assert_allclose(
        env.task.handle_points(info["qpos"])[0], obs[0, 411:417].reshape(2, 3), atol=1e-6
    )
    env.close()


# --------------------------------------------------------------------- placed states


def _placed(env: VecEnv, obj_pos: np.ndarray, tip_targets: np.ndarray | None = None) -> BatchState:
    """Env 0's batch with object 0 at ``obj_pos``; optionally every fingertip point of hand ``h`` on
    ``tip_targets[h]`` (fd = 0). The hooks read only these arrays."""
    task, st = env.task, env.state
    qpos, sens = st.qpos[:1].copy(), st.sensordata[:1].copy()
    qpos[0, task.index.obj_pos_cols[0]] = obj_pos
    if tip_targets is not None:
        for h in range(2):
            sens[0, task.index.s_tip_pos[h]] = tip_targets[h] - a([0.0, 0.0, 0.02])  # point = pos + 0.02 z
            sens[0, task.index.s_tip_quat[h]] = [1.0, 0.0, 0.0, 0.0]
    return replace(st, qpos=qpos, sensordata=sens)


@pytest.mark.parametrize(("name", "rest_z"), [("GraspAndPlace", 0.635), ("GraspAndPlaceEgg", 0.640)])
def test_block_in_the_bucket_is_success(name: str, rest_z: float) -> None:
    """The object (block, or the unseen task's egg) in the bucket; the reward is the shared formula's."""
    env = sim.make(name, num_envs=1, seed=0, autoreset=False)
    task = env.task
    inside = a([0.0, 0.2, 0.635])
    res = task.evaluate(_placed(env, inside, np.stack([BUCKET, inside])))
    assert res.success[0] and res.score[0] == 1.0 and not res.terminated[0]
    assert res.reward[0] == pytest.approx(-11.65)
    above = BUCKET + a([0.0, 0.0, 0.05])
    res = task.evaluate(_placed(env, above, np.stack([BUCKET, above])))
    assert res.success[0] and res.reward[0] == pytest.approx(19.8)
    # In the simulator: the object dropped into the bucket stays on its floor, and success is latched
    # (the egg rests 5 mm higher: its half-height is larger).
    qpos = env.state.qpos[0].copy()
    qpos[task.index.obj_pos_cols[0]] = inside
    env.set_state([0], qpos)
    for _ in range(20):
        _, _, _, info = env.step(np.zeros((1, 52)))
        assert info["step_success"][0]
    block = info["qpos"][0, task.index.obj_pos_cols[0]]
    assert np.all(np.abs(block[:2] - BUCKET[:2]) < 0.03) and block[2] == pytest.approx(rest_z, abs=2e-3)
    assert info["success"][0]
    env.close()


@pytest.mark.parametrize(("cls", "limit"), [(GraspAndPlace, 1.1), (GraspAndPlaceEgg, 1.3)])
def test_grasp_and_place_resets(cls: type, limit: float) -> None:
    env = sim.make(cls.name, num_envs=1, seed=0, autoreset=False)
    task = env.task
    start = env.state.qpos[0, task.index.obj_pos_cols[0]].copy()
    on = np.stack([BUCKET, start])
    assert not task.evaluate(_placed(env, start, on)).terminated[0]
    for fd, reset in ((limit - 0.01, False), (limit + 0.01, True)):  # hand 1's 5 tips fd/5 above the object
        tips = np.stack([BUCKET, start + a([0.0, 0.0, fd / 5])])
        assert task.evaluate(_placed(env, start, tips)).terminated[0] == reset, fd
    for y, reset in ((-0.27, False), (-0.31, True)):  # the object 0.5 m from the bucket point
        far = a([0.0, y, start[2]])
        assert task.evaluate(_placed(env, far, np.stack([BUCKET, far]))).terminated[0] == reset, y
    # Through the env: the object pushed 0.15 m away from the bucket ends the episode.
    qpos = env.state.qpos[0].copy()
    qpos[task.index.obj_pos_cols[0][1]] -= 0.15
    env.set_state([0], qpos)
    _, _, done, info = env.step(np.zeros((1, 52)))
    assert done[0] and not info["truncated"][0]
    env.close()


def test_pot_lifted_to_its_goal_is_success() -> None:
    env = sim.make("LiftUnderarm", num_envs=1, seed=0, autoreset=False)
    task, st = env.task, env.state
    assert isinstance(task, LiftUnderarm)
    qpos = st.qpos[:1].copy()
    qpos[0, task.index.obj_pos_cols[0]] = POT_GOAL
    sens = st.sensordata[:1].copy()
    sens[0, task.index.s_palm_all] = task.handle_points(qpos)[0]  # both palms on their handles
    res = task.evaluate(replace(st, qpos=qpos, sensordata=sens))
    assert res.success[0] and not res.terminated[0]
    assert res.reward[0] == pytest.approx(0.2 + 3 * 0.385)
    # Palms 0.19 m off their handles: no lift term, no reset; 0.2 m: reset.
    for off, reset in ((0.19, False), (0.2, True)):
        s = sens.copy()
        s[0, task.index.s_palm_all[0]] += [0.0, off, 0.0]
        res = task.evaluate(replace(st, qpos=qpos, sensordata=s))
        assert res.terminated[0] == reset and res.success[0]
        if not reset:
            assert res.reward[0] == pytest.approx(0.2 - off)
    # Through the env: the pot put at its goal is this step's success; the palms stayed behind.
    env.set_state([0], qpos[0])
    _, _, done, info = env.step(np.zeros((1, 52)))
    assert info["step_success"][0] and info["success"][0] and done[0] and not info["truncated"][0]
    env.close()


def test_pot_below_its_reset_height_resets() -> None:
    env = sim.make("LiftUnderarm", num_envs=1, seed=0, autoreset=False)
    task, st = env.task, env.state
    assert isinstance(task, LiftUnderarm)
    for z, reset in ((0.31, False), (0.3, True)):  # palms on the handles, only the height differs
        qpos = st.qpos[:1].copy()
        qpos[0, task.index.obj_pos_cols[0]] = [0.0, -0.6, z]
        sens = st.sensordata[:1].copy()
        sens[0, task.index.s_palm_all] = task.handle_points(qpos)[0]
        assert task.evaluate(replace(st, qpos=qpos, sensordata=sens)).terminated[0] == reset, z
    np.testing.assert_allclose(st.qpos[0, task.index.obj_pos_cols[0]], POT_START, atol=1e-9)
    env.close()


# --------------------------------------------------------------------- scripted motions


@pytest.mark.parametrize("cls", [GraspAndPlace, GraspAndPlaceEgg])
def test_scripted_push_into_the_bucket_solves_grasp_and_place(cls: type) -> None:
    """Hand 1's base goes 0.2 m forward (−x) and 0.1 m out (−y), down 0.16 m beside the object, then
    sweeps +y: the side of its palm pushes the object across towards the bucket (success d < 0.2)."""
    env = sim.make(cls.name, num_envs=2, seed=0)
    action = np.zeros((2, 52))
    early, late = [], []
    for t in range(130):
        action[1, 26:29] = (
            np.array([-0.2, min(0.25, -0.1 + max(0, t - 40) * 0.35 / 60), -0.16 * (t >= 20)]) / 0.5
        )
        _, reward, done, info = env.step(action)
        assert not done.any()
        (early if t < 20 else late).append(reward)
    hold, push = np.mean(late[-20:], axis=0)
    assert push > 1.2 > 0.5 > hold and push > np.mean(early) + 1.0, (hold, push)
    assert info["success"].tolist() == [False, True]
    assert info["qpos"][1, env.task.index.obj_pos_cols[0][1]] > 0.0, "the object crossed the table's centre"
    env.close()


def test_scripted_lift_solves_lift_underarm() -> None:
    """Both bases move 0.13 m towards the pot and 0.05 m up (palm points onto the handles), then lift
    0.42 m over 200 steps: the palms carry the pot by its handles to the goal."""
    env = sim.make("LiftUnderarm", num_envs=2, seed=0)
    action = np.zeros((2, 52))
    action[1, [6 + k for k in range(20)] + [32 + k for k in range(20)]] = -1.0  # fingers flat
    action[1, [1, 27]] = [-0.13 / 0.5, 0.13 / 0.5]
    rs = []
    for t in range(290):
        action[1, [2, 28]] = (0.05 + min(0.42, max(0, t - 60) * 0.42 / 200)) / 0.5
        _, reward, done, info = env.step(action)
        assert not done.any()
        rs.append(reward)
    hold, reach = rs[50]
    assert hold == pytest.approx(0.2 - 2 * 0.139, abs=0.015) and reach > hold + 0.08, (hold, reach)
    assert rs[-1][1] > 1.15 and info["success"].tolist() == [False, True]
    env.close()
