"""Reward and success formulas against hand-computed cases of Bi-DexHands' compute_hand_reward formulas (sim/rewards.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import rewards
from sim import rotations as R


def _q(angle: float, axis: tuple[float, float, float]) -> np.ndarray:
    return R.quat_from_angle_axis(angle, np.array(axis, dtype=float))


def test_rotation_distance_hand_cases() -> None:
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    assert R.rotation_distance(ident, ident) == pytest.approx(0.0)
    assert R.rotation_distance(_q(math.pi / 2, (0, 0, 1)), ident) == pytest.approx(math.pi / 2)
    assert R.rotation_distance(_q(0.3, (1, 0, 0)), _q(-0.2, (1, 0, 0))) == pytest.approx(0.5)
    # q and -q are the same rotation.
    assert R.rotation_distance(-_q(0.4, (0, 1, 0)), _q(0.4, (0, 1, 0))) == pytest.approx(0.0, abs=1e-7)
    assert R.rotation_distance(_q(math.pi, (0, 1, 0)), ident) == pytest.approx(math.pi)


def test_catch_reward_hand_cases() -> None:
    assert rewards.catch_reward(np.array(0.0), np.array(0.0)) == pytest.approx(1.0)
    # d = 0.1 m, rot = 0.5 rad: exp(-0.2 * (50 * 0.1 + 0.5)) = exp(-1.1)
    assert rewards.catch_reward(np.array(0.1), np.array(0.5)) == pytest.approx(math.exp(-1.1))
    # CatchOver2Underarm's scale 20: exp(-0.2 * (20 * 0.45 + 0)) = exp(-1.8)
    assert rewards.catch_reward(np.array(0.45), np.array(0.0), 20.0) == pytest.approx(math.exp(-1.8))
    # HandOver start: egg 0.25 m from the goal, random rotation pi/2 -> exp(-0.2 * (12.5 + pi/2))
    assert rewards.catch_reward(np.array(0.25), np.array(math.pi / 2)) == pytest.approx(
        math.exp(-0.2 * (12.5 + math.pi / 2))
    )
    d = np.linspace(0.0, 0.5, 11)
    r = rewards.catch_reward(d, np.zeros_like(d))
    assert np.all(np.diff(r) < 0), "reward falls with distance"


def test_two_object_rewards() -> None:
    assert rewards.two_catch_reward(
        np.array(0.0), np.array(0.0), np.array(0.0), np.array(0.0)
    ) == pytest.approx(2.0)
    got = rewards.two_catch_reward(np.array(0.1), np.array(0.0), np.array(0.2), np.array(1.0))
    assert got == pytest.approx(math.exp(-1.0) + math.exp(-0.2 * 11.0))
    assert rewards.two_catch_abreast_reward(np.array(0.0), np.array(0.0)) == pytest.approx(1.0)
    assert rewards.two_catch_abreast_reward(np.array(0.05), np.array(0.05)) == pytest.approx(math.exp(-1.0))


def test_shadow_hand_reward_hand_cases() -> None:
    a = np.zeros((1, 20))
    # At the goal: -10*0 + 1/(0 + 0.1) - 0 + 250 = 260
    assert rewards.shadow_hand_reward(np.array([0.0]), np.array([0.0]), a)[0] == pytest.approx(260.0)
    # d = 0.05, rot = 0.5, all actions 1: -0.5 + 1/0.6 - 0.0002*20 (no bonus)
    got = rewards.shadow_hand_reward(np.array([0.05]), np.array([0.5]), np.ones((1, 20)))[0]
    assert got == pytest.approx(-0.5 + 1 / 0.6 - 0.004)
    # The bonus switches on at rot <= 0.1 exactly.
    at, above = rewards.shadow_hand_reward(np.array([0.0, 0.0]), np.array([0.1, 0.1001]), np.zeros((2, 20)))
    assert at - above > 249.0


def test_success_thresholds() -> None:
    np.testing.assert_array_equal(
        rewards.catch_success(np.array([0.0, 0.0299, 0.03, 0.5])), [True, True, False, False]
    )
    np.testing.assert_array_equal(
        rewards.two_catch_success(np.array([0.01, 0.03, 0.05]), np.array([0.01, 0.03, 0.0])),
        [True, False, True],
    )
    np.testing.assert_array_equal(
        rewards.shadow_hand_goal_reached(np.array([0.05, 0.1, 0.2])), [True, True, False]
    )


def test_euler_and_isaac_pose_conventions() -> None:
    # Isaac's from_euler_zyx(0, 0, pi) is a half turn about z.
    q = R.quat_from_euler_zyx(0.0, 0.0, math.pi)
    np.testing.assert_allclose(np.abs(q), [0.0, 0.0, 0.0, 1.0], atol=1e-12)
    q = R.quat_from_euler_zyx(0.3, -0.2, 0.1)
    np.testing.assert_allclose(R.euler_xyz(q), [0.3, -0.2, 0.1], atol=1e-12)
    np.testing.assert_allclose(R.wxyz_to_xyzw(np.array([1.0, 2.0, 3.0, 4.0])), [2.0, 3.0, 4.0, 1.0])
    v = R.quat_rotate(_q(math.pi / 2, (0, 0, 1)), np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(v, [0.0, 1.0, 0.0], atol=1e-12)


def test_scalar_rotation_samplers_match_the_batched_formulas() -> None:
    from sim.tasks.base import _rotation

    for r0, r1 in ((0.3, -0.7), (-1.0, 0.5), (0.9, 0.1)):
        np.testing.assert_allclose(_rotation("random", r0, r1), R.randomize_rotation(r0, r1), atol=1e-12)
        np.testing.assert_allclose(_rotation("pen", r0, r1), R.randomize_rotation_pen(r0), atol=1e-12)
