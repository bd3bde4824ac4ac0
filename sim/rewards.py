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


PUSH_BLOCK_SUCCESS_DIST = 0.1
"""PushBlock: a block is at its goal when ``d ≤ 0.1`` m."""

PUSH_BLOCK_RESET_FD = 1.2
"""PushBlock: the episode resets when either hand's ``fd ≥ 1.2`` m."""

BLOCK_STACK_RESET_FD = 0.75
"""BlockStack: the episode resets when either hand's ``fd ≥ 0.75`` m."""


def fingertip_distance(tips: Array, point: Array) -> Array:
    """Bi-DexHands ``fd``: the sum over the 5 fingertip points ``tips [N, 5, 3]`` of their distance to
    ``point [N, 3]``."""
    return np.sum(np.linalg.norm(tips - point[..., None, :], axis=-1), axis=-1)


def push_block_reward(fd_r: Array, fd_l: Array, d_r: Array, d_l: Array) -> Array:
    """PushBlock (fork): ``0.2·(1.2 − fd_R) + 0.2·(1.2 − fd_L) + [fd_R ≤ 0.5 ∧ fd_L ≤ 0.5]·(5·exp(−2·(d_L + d_R)) − 2)``.

    ``fd_X`` is hand X's fingertip distance to its own block, ``d_X`` that block's distance to its
    goal. With both hands on their blocks the push term runs from ``5·e^{-0.8} − 2 ≈ 0.25`` at the
    start (each block 0.2 m from its goal) to 3 with both blocks at their goals.
    """
    push = np.where((fd_r <= 0.5) & (fd_l <= 0.5), 5.0 * np.exp(-2.0 * (d_l + d_r)) - 2.0, 0.0)
    return 0.2 * (1.2 - fd_r) + 0.2 * (1.2 - fd_l) + push


def push_block_score(d_r: Array, d_l: Array) -> Array:
    """PushBlock success score: 1 when both blocks are within 0.1 m of their goals, 0.5 when one is."""
    n_in = (d_r <= PUSH_BLOCK_SUCCESS_DIST).astype(np.float64) + (d_l <= PUSH_BLOCK_SUCCESS_DIST)
    return 0.5 * n_in


def block_stack_terms(d1: Array, d2: Array, z1: Array, s1_z: float) -> tuple[Array, Array]:
    """BlockStack's lift and stack terms before the fingertip gate: ``2·(0.24 − d1 − d2)`` and
    ``[d1 < 0.07 ∧ d2 < 0.07]·50·(0.05 − |s1_z − z1|)``.

    ``d1`` is the top block's distance to ``s1``, ``d2`` the bottom block's to ``s2``, ``z1`` the
    top block's height and ``s1_z`` the height of ``s1``.
    """
    stack = np.where((d1 < 0.07) & (d2 < 0.07), 50.0 * (0.05 - np.abs(s1_z - z1)), 0.0)
    return 2.0 * (0.24 - d1 - d2), stack


def block_stack_reward(fd_r: Array, fd_l: Array, d1: Array, d2: Array, z1: Array, s1_z: float) -> Array:
    """BlockStack: ``1.5 − fd_R − fd_L + [fd_R < 0.5 ∧ fd_L < 0.5]·2·(0.24 − d1 − d2)
    + [d1 < 0.07 ∧ d2 < 0.07]·50·(0.05 − |s1_z − z1|)`` (see `block_stack_terms`).

    The stack term is 2.5 with the top block exactly at ``s1``'s height.
    """
    lift, stack = block_stack_terms(d1, d2, z1, s1_z)
    return 1.5 - fd_r - fd_l + np.where((fd_r < 0.5) & (fd_l < 0.5), lift, 0.0) + stack


def block_stack_success(d1: Array, d2: Array, z1: Array, s1_z: float) -> NDArray[np.bool_]:
    """BlockStack: the stack term exceeds 1, i.e. both blocks within 0.07 m of ``s1``/``s2`` and the
    top block within 0.03 m of ``s1``'s height."""
    return block_stack_terms(d1, d2, z1, s1_z)[1] > 1.0


GRASP_AND_PLACE_SUCCESS_DIST = 0.2
"""GraspAndPlace: success when the block is within 0.2 m of the bucket point."""

GRASP_AND_PLACE_RESET_FD = 1.1
"""GraspAndPlace (fork): the episode resets when either hand's ``fd ≥ 1.1`` m."""

GRASP_AND_PLACE_EGG_RESET_FD = 1.3
"""GraspAndPlaceEgg (fork): ``fd ≥ 1.3`` m."""

GRASP_AND_PLACE_RESET_DIST = 0.5
"""GraspAndPlace (fork): the episode also resets when the block is 0.5 m or more from the bucket."""

GRASP_REST_Z = 0.625
"""The fork's block rest height in ``grasp_rew`` (a 0.05 m cube on the 0.6 m table)."""


def _signed_square(x: Array) -> Array:
    return np.sign(x) * x**2


def grasp_and_place_reward(fd_r: Array, fd_l: Array, bucket: Array, block: Array, bucket_up: Array) -> Array:
    """GraspAndPlace (fork's shaped reward): ``r_R + r_L + rot + up + bucket_up + grasp`` with

    - ``r_R = clip(−0.5·fd_R, −0.75, −0.25)``, ``r_L = clip(−0.5·fd_L, −0.75, −0.2)`` (hand 0's
      fingertips to the bucket point, hand 1's to the block);
    - ``rot = 5·sgn(c1)·c1²``, ``c1 = u · (block − bucket)/‖block − bucket‖`` with ``u`` the bucket's
      up axis in the world (``bucket_up [N, 3]``): 5 with the block straight above the bucket point;
    - ``bucket_up = sgn(c2)·c2²``, ``c2 = u_z`` (1 for an upright bucket);
    - ``up = (2 − 5·‖block − bucket‖)·(rot + 1)``;
    - ``grasp = 50·min(|block_z − 0.625|, 0.1)`` (up to 5 for lifting the block 0.1 m).

    ``bucket`` and ``block`` are ``[N, 3]`` points.
    """
    r_r = np.clip(-0.5 * fd_r, -0.75, -0.25)
    r_l = np.clip(-0.5 * fd_l, -0.75, -0.2)
    rel = block - bucket
    dist = np.linalg.norm(rel, axis=-1)
    c1 = np.sum(bucket_up * rel, axis=-1) / np.maximum(dist, 1e-9)
    rot = 5.0 * _signed_square(c1)
    upright = _signed_square(bucket_up[..., 2])
    up = (2.0 - 5.0 * dist) * (rot + 1.0)
    grasp = 50.0 * np.minimum(np.abs(block[..., 2] - GRASP_REST_Z), 0.1)
    return r_r + r_l + rot + up + upright + grasp


def grasp_and_place_success(dist: Array) -> NDArray[np.bool_]:
    """GraspAndPlace: ``‖bucket − block‖ < 0.2``."""
    return dist < GRASP_AND_PLACE_SUCCESS_DIST


LIFT_SUCCESS_DIST = 0.05
"""LiftUnderarm: success when the pot is within 0.05 m of its goal."""

LIFT_GRIP_DIST = 0.08
"""LiftUnderarm: the lift term counts once both palms are within 0.08 m of their handles."""

LIFT_RESET_HANDLE_DIST = 0.2
"""LiftUnderarm: the episode resets when either palm is 0.2 m or more from its handle."""

LIFT_RESET_Z = 0.3
"""LiftUnderarm: the episode resets when the pot's z ≤ 0.3 m."""


def lift_underarm_reward(d_r: Array, d_l: Array, d: Array) -> Array:
    """LiftUnderarm: ``0.2 − d_R − d_L + [d_R < 0.08 ∧ d_L < 0.08]·3·(0.385 − d)``.

    ``d_X`` is hand X's palm point's distance to its handle, ``d`` the pot's distance to its goal
    (0.4 m above the start, so the gated term is −0.045 at the start and 1.155 at the goal).
    """
    lift = np.where((d_r < LIFT_GRIP_DIST) & (d_l < LIFT_GRIP_DIST), 3.0 * (0.385 - d), 0.0)
    return 0.2 - d_r - d_l + lift


def lift_underarm_success(d: Array) -> NDArray[np.bool_]:
    """LiftUnderarm: ``d < 0.05``."""
    return d < LIFT_SUCCESS_DIST


SWITCH_REST_SUM = 1.4
"""Switch: the fork's constant in ``1.4 − (zR + zL)``: the two button points' heights at rest."""

SWITCH_SUCCESS_DROP = 0.05
"""Switch: success when the buttons' summed drop ``1.4 − (zR + zL)`` exceeds 0.05 m."""


def switch_press(z_r: Array, z_l: Array) -> Array:
    """Switch: ``1.4 − (zR + zL)``, the summed drop of the two button points below their rest height."""
    return SWITCH_REST_SUM - (z_r + z_l)


def switch_reward(fd_r: Array, fd_l: Array, z_r: Array, z_l: Array) -> Array:
    """Switch (fork): ``2 − fd_R − fd_L + 50·(1.4 − (zR + zL))``, with raw fingertip distances
    (the docs' ``exp(−10·fd)`` is not in the code) and ``zX`` the height of switch X's button point."""
    return 2.0 - fd_r - fd_l + 50.0 * switch_press(z_r, z_l)


def switch_success(z_r: Array, z_l: Array) -> NDArray[np.bool_]:
    """Switch: ``1.4 − (zR + zL) > 0.05``."""
    return switch_press(z_r, z_l) > SWITCH_SUCCESS_DROP


DOOR_GATE_FD = 0.5
"""Door tasks: the handle term counts once both hands' ``fd < 0.5``."""

DOOR_SUCCESS_DY = 0.5
"""Door tasks: the handles' y distance ``|yR − yL|`` is compared with 0.5 m (open: above, close: below)."""

DOOR_RESET_FD = 1.5
"""Door tasks: the episode resets when either hand's ``fd ≥ 1.5`` m."""


def door_open_reward(fd_r: Array, fd_l: Array, y_r: Array, y_l: Array, scale: float = 2.0) -> Array:
    """DoorOpenOutward / DoorOpenInward: ``2 − fd_R − fd_L + [fd_R < 0.5 ∧ fd_L < 0.5]·scale·|yR − yL|``.

    ``yX`` is the y coordinate of leaf X's handle point; ``scale`` is 2 (the fork's DoorOpenInward: 5).
    """
    gate = (fd_r < DOOR_GATE_FD) & (fd_l < DOOR_GATE_FD)
    return 2.0 - fd_r - fd_l + np.where(gate, scale * np.abs(y_r - y_l), 0.0)


DOOR_CLOSE_OUTWARD_CONSTANT = 6.0
"""DoorCloseOutward: the fork's constant term of the reward (the other door tasks' is 2)."""

DOOR_CLOSE_OUTWARD_RESET_FD = 3.0
"""DoorCloseOutward: the episode resets when either hand's ``fd ≥ 3`` m (the other door tasks: 1.5)."""


def door_close_reward(fd_r: Array, fd_l: Array, y_r: Array, y_l: Array, constant: float = 2.0) -> Array:
    """DoorCloseInward / DoorCloseOutward: ``c − fd_R − fd_L + [fd_R < 0.5 ∧ fd_L < 0.5]·(1 − 2·|yR − yL|)``.

    ``yX`` is the y coordinate of leaf X's handle point; ``constant`` ``c`` is 2 (the fork's
    DoorCloseOutward: 6).
    """
    gate = (fd_r < DOOR_GATE_FD) & (fd_l < DOOR_GATE_FD)
    return constant - fd_r - fd_l + np.where(gate, 1.0 - 2.0 * np.abs(y_r - y_l), 0.0)


def door_open_success(y_r: Array, y_l: Array) -> NDArray[np.bool_]:
    """Door open tasks: ``|yR − yL| > 0.5``."""
    return np.abs(y_r - y_l) > DOOR_SUCCESS_DY


def door_close_success(y_r: Array, y_l: Array) -> NDArray[np.bool_]:
    """Door close tasks: ``|yR − yL| < 0.5``."""
    return np.abs(y_r - y_l) < DOOR_SUCCESS_DY


PEN_GATE_FD = 0.75
"""Pen: the pull term counts once both hands' ``fd < 0.75``."""

PEN_SUCCESS = 1.5
"""Pen: success when ``5·‖hR − hL‖ > 1.5`` (the task points 0.3 m apart)."""

PEN_RESET_FD = 1.5
"""Pen: the episode resets when either hand's ``fd ≥ 1.5`` m."""


def pen_reward(fd_r: Array, fd_l: Array, dist: Array) -> Array:
    """Pen: ``exp(−10·fd_R) + exp(−10·fd_L) + [fd_R < 0.75 ∧ fd_L < 0.75]·(5·‖hR − hL‖ − 0.8)``.

    ``dist`` is ``‖hR − hL‖``, the distance between the cap's task point (hand 0's) and the barrel's
    (hand 1's); the gated term is 0 at 0.16 m (the closed pen) and 0.7 at success (0.3 m).
    """
    gate = (fd_r < PEN_GATE_FD) & (fd_l < PEN_GATE_FD)
    return np.exp(-10.0 * fd_r) + np.exp(-10.0 * fd_l) + np.where(gate, 5.0 * dist - 0.8, 0.0)


def pen_success(dist: Array) -> NDArray[np.bool_]:
    """Pen: ``5·‖hR − hL‖ > 1.5``."""
    return 5.0 * dist > PEN_SUCCESS


SCISSORS_GATE_FD = 0.7
"""Scissors: the opening term counts once both hands' ``fd < 0.7``."""

SCISSORS_CLOSED = -0.59
"""Scissors: the fork's constant in ``0.59 + q``, its reset angle."""

SCISSORS_SUCCESS_Q = -0.3
"""Scissors: success when the hinge angle ``q > −0.3``."""

SCISSORS_RESET_FD = 1.75
"""Scissors: the episode resets when either hand's ``fd ≥ 1.75`` m."""

SCISSORS_RESET_UP = -0.5
"""Scissors: the episode resets when the opening term ``up_rew < −0.5``."""


def scissors_up_rew(fd_r: Array, fd_l: Array, q: Array) -> Array:
    """Scissors' ``up_rew``: ``[fd_R < 0.7 ∧ fd_L < 0.7]·5·(0.59 + q)`` with ``q`` the hinge angle."""
    gate = (fd_r < SCISSORS_GATE_FD) & (fd_l < SCISSORS_GATE_FD)
    return np.where(gate, 5.0 * (q - SCISSORS_CLOSED), 0.0)


def scissors_reward(fd_r: Array, fd_l: Array, q: Array) -> Array:
    """Scissors: ``2 + up_rew − fd_R − fd_L`` (`scissors_up_rew`); ``up_rew`` runs from −0.035 at the
    hinge's lower limit −0.597 to 4.95 at its upper limit 0.4."""
    return 2.0 + scissors_up_rew(fd_r, fd_l, q) - fd_r - fd_l


def scissors_success(q: Array) -> NDArray[np.bool_]:
    """Scissors: ``q > −0.3``."""
    return q > SCISSORS_SUCCESS_Q


BOTTLE_CAP_GATE_FD = 0.3
"""BottleCap: the lift term counts once hand 0's ``fd_cap ≤ 0.3``."""

BOTTLE_CAP_SUCCESS_LIFT = 0.03
"""BottleCap: success when ``‖cap_up − bottle‖ > 0.03`` m."""

BOTTLE_CAP_RESET_Z = 0.5
"""BottleCap: the episode resets when the cap point's z ≤ 0.5 m."""

BOTTLE_CAP_RESET_RIGHT = 0.5
"""BottleCap: the episode resets when hand 0's palm point is 0.5 m or more from the cap point."""

BOTTLE_CAP_RESET_LEFT = 0.2
"""BottleCap: the episode resets when hand 1's palm point is 0.2 m or more from the bottle."""


def bottle_cap_reward(fd_cap: Array, d_left: Array, lift: Array) -> Array:
    """BottleCap: ``2 − fd_cap − ‖L_palm − bottle‖ + [fd_cap ≤ 0.3]·30·‖cap_up − bottle‖``.

    ``fd_cap`` is hand 0's fingertip distance to the cap point, ``d_left`` = ``‖L_palm − bottle‖``
    hand 1's palm point to the bottle's root, ``lift`` = ``‖cap_up − bottle‖`` (the cap frame's
    origin to the bottle's root: 0 closed, the slide's travel when lifted; the gated term is 0.9
    at success, 0.03 m).
    """
    return 2.0 - fd_cap - d_left + np.where(fd_cap <= BOTTLE_CAP_GATE_FD, 30.0 * lift, 0.0)


def bottle_cap_success(lift: Array) -> NDArray[np.bool_]:
    """BottleCap: ``‖cap_up − bottle‖ > 0.03``."""
    return lift > BOTTLE_CAP_SUCCESS_LIFT


def bottle_cap_reset(cap_z: Array, d_right: Array, d_left: Array) -> NDArray[np.bool_]:
    """BottleCap's reset rule: ``cap_z ≤ 0.5 ∨ ‖R_palm − cap‖ ≥ 0.5 ∨ ‖L_palm − bottle‖ ≥ 0.2``."""
    return (
        (cap_z <= BOTTLE_CAP_RESET_Z)
        | (d_right >= BOTTLE_CAP_RESET_RIGHT)
        | (d_left >= BOTTLE_CAP_RESET_LEFT)
    )


SWING_CUP_GATE_FD = 0.4
"""SwingCup: the turning term counts once both hands' ``fd < 0.4``."""

SWING_CUP_ROT_SCALE = 5.0
"""SwingCup: the numerator of the turning term ``5/(|rot| + 0.1) − 1``."""

SWING_CUP_ROT_EPS = 0.1
"""SwingCup: ``rot_eps`` of the turning term."""

SWING_CUP_SUCCESS_ROT = 0.785
"""SwingCup: success when the cup's rotation error to its goal ``rot < 0.785`` rad (45°)."""

SWING_CUP_RESET_Z = 0.3
"""SwingCup: the episode resets when the cup's root is at z ≤ 0.3 m (off the table)."""


def swing_cup_reward(fd_r: Array, fd_l: Array, rot: Array) -> Array:
    """SwingCup: ``−fd_R − fd_L + [fd_R < 0.4 ∧ fd_L < 0.4]·(5/(|rot| + 0.1) − 1)``.

    ``fd_X`` is hand X's fingertip distance to its own handle point and ``rot`` the cup's rotation
    error to its goal orientation (`sim.rotations.rotation_distance`): π at reset (the goal is the
    cup turned half a turn about z), where the gated term is 0.54; 4.65 at success (0.785 rad).
    """
    gate = (fd_r < SWING_CUP_GATE_FD) & (fd_l < SWING_CUP_GATE_FD)
    turn = SWING_CUP_ROT_SCALE / (np.abs(rot) + SWING_CUP_ROT_EPS) - 1.0
    return -fd_r - fd_l + np.where(gate, turn, 0.0)


def swing_cup_success(rot: Array) -> NDArray[np.bool_]:
    """SwingCup: ``rot < 0.785``."""
    return rot < SWING_CUP_SUCCESS_ROT


def swing_cup_reset(cup_z: Array) -> NDArray[np.bool_]:
    """SwingCup's reset rule: ``cup_z ≤ 0.3``."""
    return cup_z <= SWING_CUP_RESET_Z


KETTLE_GATE_FD = 0.7
"""Kettle: the pouring term counts once both hands' ``fd < 0.7``."""

KETTLE_SUCCESS_DIST = 0.05
"""Kettle: success when the spout is within 0.05 m of the bucket point."""

KETTLE_RESET_Z = 0.2
"""Kettle: the episode resets when the bucket point is at z ≤ 0.2 m (the bucket off the table)."""


def kettle_reward(fd_r: Array, fd_l: Array, d_spout: Array) -> Array:
    """Kettle: ``1 + [fd_R < 0.7 ∧ fd_L < 0.7]·(0.5 − 2·‖bucket − spout‖) − fd_R − fd_L``.

    ``fd_R`` is hand 0's fingertip distance to the kettle's handle point, ``fd_L`` hand 1's to the
    bucket point, ``d_spout = ‖bucket − spout‖`` the spout's distance to the bucket point; the gated
    term is 0.4 at success (0.05 m) and 0.5 with the spout at the point.
    """
    gate = (fd_r < KETTLE_GATE_FD) & (fd_l < KETTLE_GATE_FD)
    return 1.0 + np.where(gate, 0.5 - 2.0 * d_spout, 0.0) - fd_r - fd_l


def kettle_success(d_spout: Array) -> NDArray[np.bool_]:
    """Kettle: ``‖bucket − spout‖ < 0.05``."""
    return d_spout < KETTLE_SUCCESS_DIST


def kettle_reset(bucket_z: Array) -> NDArray[np.bool_]:
    """Kettle's reset rule: the bucket point's ``z ≤ 0.2``."""
    return bucket_z <= KETTLE_RESET_Z


RE_ORIENTATION_GOAL_ROT = 0.1
"""ReOrientation: a cube reaches its goal when ``rot < 0.1`` rad."""

RE_ORIENTATION_BONUS = 500.0
"""ReOrientation: the goal bonus (the fork's ``reachGoalBonus``)."""

RE_ORIENTATION_RESET_Z = 0.2
"""ReOrientation: the episode resets when either cube's centre is at z ≤ 0.2 m (dropped)."""


def re_orientation_goal_reached(rot1: Array, rot2: Array) -> NDArray[np.bool_]:
    """ReOrientation: ``rot₁ < 0.1 ∨ rot₂ < 0.1`` (both goals are redrawn; the episode goes on)."""
    return (np.abs(rot1) < RE_ORIENTATION_GOAL_ROT) | (np.abs(rot2) < RE_ORIENTATION_GOAL_ROT)


def re_orientation_reward(d1: Array, rot1: Array, d2: Array, rot2: Array, actions: Array) -> Array:
    """ReOrientation: ``−10·(d₁ + d₂) + 1/(|rot₁| + 0.1) + 1/(|rot₂| + 0.1) − 0.0002·‖a‖²
    + 500·[rot₁ < 0.1 ∨ rot₂ < 0.1]``.

    ``d_k`` and ``rot_k`` are cube k's distance and rotation error to its goal; ``actions`` is the
    whole ``[N, 40]`` action vector (both hands). The bonus is `re_orientation_goal_reached`.
    """
    action_penalty = np.sum(np.square(actions), axis=-1)
    rot_rew = 1.0 / (np.abs(rot1) + 0.1) + 1.0 / (np.abs(rot2) + 0.1)
    bonus = RE_ORIENTATION_BONUS * re_orientation_goal_reached(rot1, rot2)
    return -10.0 * (d1 + d2) + rot_rew - 0.0002 * action_penalty + bonus


def re_orientation_reset(z1: Array, z2: Array) -> NDArray[np.bool_]:
    """ReOrientation's reset rule: either cube's ``z ≤ 0.2``."""
    return (z1 <= RE_ORIENTATION_RESET_Z) | (z2 <= RE_ORIENTATION_RESET_Z)
