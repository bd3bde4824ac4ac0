"""Bi-DexHands reward and success formulas, one function each, batched over environments.

Notation (as in Bi-DexHands' ``compute_hand_reward`` of each task): ``d = ‖target_pos − object_pos‖``
in metres, ``rot`` the rotation error of `sim.rotations.rotation_distance` in radians. Every argument is an array ``[N]`` (or broadcastable)
and every result is ``[N]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

CATCH_SUCCESS_DIST = 0.03
"""Catch family and HandOver: success when ``d < 0.03`` m."""

TWO_CATCH_SUCCESS_DIST = 0.06
"""Two-object catches: success when ``d₁ + d₂ < 0.06`` m."""

SHADOW_HAND_SUCCESS_ROT = 0.1
"""ShadowHand: a goal is reached when ``rot ≤ 0.1`` rad."""

SHADOW_HAND_FALL_DIST = 0.24
"""ShadowHand: the episode resets when ``d ≥ 0.24`` m."""


def catch_reward(d: Array, rot: Array, dist_scale: float = 50.0) -> Array:
    """HandOver and catch family: ``r = exp(−0.2·(dist_scale·d + rot))``.

    ``dist_scale`` is 50 for HandOver, CatchUnderarm, CatchAbreast and the pen variants, 20 for
    CatchOver2Underarm. The upstream +250 bonus needs ``d ≤ 0`` and never fires; it is left out.
    The maximum is 1 at ``d = rot = 0``.
    """
    return np.exp(-0.2 * (dist_scale * d + rot))


def two_catch_reward(d1: Array, rot1: Array, d2: Array, rot2: Array, dist_scale: float = 50.0) -> Array:
    """TwoCatchUnderarm: ``r = exp(−0.2·(50·d₁ + rot₁)) + exp(−0.2·(50·d₂ + rot₂))``; maximum 2."""
    return catch_reward(d1, rot1, dist_scale) + catch_reward(d2, rot2, dist_scale)


def two_catch_abreast_reward(d1: Array, d2: Array) -> Array:
    """TwoCatchAbreast (fork): ``r = exp(−0.2·50·(d₁ + d₂))``, no rotation term; maximum 1."""
    return np.exp(-0.2 * 50.0 * (d1 + d2))


def shadow_hand_reward(d: Array, rot: Array, actions: Array) -> Array:
    """ShadowHand (IsaacGymEnvs): ``r = −10·d + 1/(|rot| + 0.1) − 0.0002·‖a‖² + 250·[rot ≤ 0.1]``.

    ``actions`` is ``[N, 20]``; the fall penalty of the config is 0 and left out.
    """
    action_penalty = np.sum(np.square(actions), axis=-1)
    reached = np.abs(rot) <= SHADOW_HAND_SUCCESS_ROT
    return -10.0 * d + 1.0 / (np.abs(rot) + 0.1) - 0.0002 * action_penalty + 250.0 * reached


def catch_success(d: Array) -> NDArray[np.bool_]:
    """HandOver and catch family: ``d < 0.03``."""
    return d < CATCH_SUCCESS_DIST


def two_catch_success(d1: Array, d2: Array) -> NDArray[np.bool_]:
    """Two-object catches: ``d₁ + d₂ < 0.06``."""
    return (d1 + d2) < TWO_CATCH_SUCCESS_DIST


def shadow_hand_goal_reached(rot: Array) -> NDArray[np.bool_]:
    """ShadowHand: ``|rot| ≤ 0.1`` (a new goal orientation is drawn; the episode goes on)."""
    return np.abs(rot) <= SHADOW_HAND_SUCCESS_ROT
