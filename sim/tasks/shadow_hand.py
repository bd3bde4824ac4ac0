"""The cube-reorientation tasks: ShadowHand, one fixed hand reorients a cube in its palm (IsaacGymEnvs
``ShadowHand``, the fork's ``bi-dexhands/tasks/shadow_hand.py``), and ReOrientation, two fixed hands
each reorient their own cube (upstream ``shadow_hand_re_orientation.py``; optional, not among the
paper's seen or unseen tasks, `sim.registry.OPTIONAL_TASKS`).

Both draw a new goal orientation whenever a goal is reached (``StepResult.goal_reached``; `sim.vec`
redraws every object's goal and moves the goal markers) and go on with the episode."""

from __future__ import annotations

import numpy as np

from sim import rewards
from sim.hands import HandPlacement
from sim.rewards import SHADOW_HAND_FALL_DIST, shadow_hand_goal_reached, shadow_hand_reward
from sim.tasks.base import BOOL, F64, BatchState, ObjectSlot, StepResult, Task, TaskConfig
from sim.tasks.observations import Segment


class ShadowHand(Task):
    """Turn the cube in the palm to a random goal orientation, again and again.

    - Hand at (0, 0, 0.5), palm up, base fixed. Cube (0.05 m) at hand + (0, −0.39, 0.10) ± 0.01,
      random orientation. The target position is the cube start − 0.04 z; the goal marker is
      drawn at target + (−0.2, −0.06, 0.12), as in IsaacGymEnvs.
    - Actions 20 absolute finger targets. Observations 211: joint pos 24, 0.2·vel 24, 10·force 24,
      object pose/vel 13, goal pose 7, Δquat 4, fingertips 65, fingertip wrenches 30, actions 20.
    - Reward ``−10·d + 1/(|rot| + 0.1) − 0.0002‖a‖² + 250·[rot ≤ 0.1]``; when ``rot ≤ 0.1`` a new
      goal orientation is drawn and the episode goes on. Success (latched) = at least one goal
      reached this episode. Reset when ``d ≥ 0.24`` or after 599 steps (``EL − 1``, EL 600).

    Deviations: the cube is gymnasium-robotics' 0.05 m block (density 567), standing in for
    ``cube_multicolor.urdf``; success (latched) is "a goal was reached", since IsaacGymEnvs counts
    goals instead. Scene-wide choices are in `sim.hands`.
    """

    name = "ShadowHand"

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(HandPlacement("R/", (0.0, 0.0, 0.5)),),
            objects=(
                ObjectSlot("cube", (0.0, -0.39, 0.6), (0.0, -0.39, 0.56), marker_offset=(-0.2, -0.06, 0.12)),
            ),
            episode_length=600,
            timeout_margin=1,
            dof_noise=0.2,
            pos_noise=0.01,
        )

    def _obs_segments(self) -> list[Segment]:
        hand = self._hand_segments(0)  # pos, vel, force, tips, ft, actions
        return hand[:3] + self._object_segments(0) + hand[3:]

    def evaluate(self, st: BatchState) -> StepResult:
        d, rot, pos, _ = self.goal_errors(st)
        reached = shadow_hand_goal_reached(rot[:, 0])
        return StepResult(
            reward=self._get_reward(d, rot, st),
            success=reached,
            terminated=self._get_terminated(pos, st, d),
            goal_reached=reached,
        )

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        return shadow_hand_reward(d[:, 0], rot[:, 0], st.actions)

    def _get_success(self, d: F64, rot: F64) -> BOOL:
        return shadow_hand_goal_reached(rot[:, 0])

    def _get_terminated(self, obj_pos: F64, st: BatchState, d: F64 | None = None) -> BOOL:
        if d is None:
            d = np.linalg.norm(st.goal_pos[:, 0] - obj_pos[:, 0], axis=-1)[:, None]
        return d[:, 0] >= SHADOW_HAND_FALL_DIST


RE_ORIENTATION_MARKER_OFFSET = (0.0, 0.0, 0.12)
"""ReOrientation draws each goal marker 0.12 m above its target (upstream: at the target itself)."""


class ReOrientation(Task):
    """Both hands turn their own cube in the palm to its goal orientation, again and again
    (upstream ``shadow_hand_re_orientation``; optional).

    - Hands: H0 (0, 0, 0.5), H1 (0, −1.15, 0.5) turned π about z; both palm up, bases fixed (as
      HandOver). Cubes (0.05 m, as ShadowHand's) at (0, −0.39, 0.6) and (0, −0.76, 0.6) ± 0.01 (each
      0.39 m along its hand's fingers and 0.1 m up, dropping into the palm), random orientations;
      targets 0.04 m below the starts, (0, −0.39, 0.56) and (0, −0.76, 0.56), with random goal
      orientations; joints reset to ``0.2·U(lo, hi)``.
    - Actions 40: 20 absolute finger targets per hand. Observations 422: hands 2 × 187, then per cube
      pose 7, linvel 3, 0.2·angvel 3, goal pose 7, ``q_obj ⊗ q_goal*`` 4.
    - Reward ``−10·(d₁ + d₂) + 1/(|rot₁| + 0.1) + 1/(|rot₂| + 0.1) − 0.0002·‖a‖² + 500·[rot₁ < 0.1 ∨
      rot₂ < 0.1]`` (``a`` all 40 actions); when either ``rot < 0.1`` both goals are redrawn and the
      episode goes on. Success (latched) = a goal reached this episode. Reset when either cube's
      z ≤ 0.2 (dropped) or after 600 steps.

    Not in Ding et al.'s lists (the fork's scripts call it "unrecognized"). Deviations: upstream
    computes the goal flag as ``where(rot₁ < 0.1, 1, flag)`` and then overwrites it with
    ``where(rot₂ < 0.1, 1, flag)`` from the old flag, so only cube 2 can reach a goal; here either
    cube does (the evident intent; TASKS.md writes one ``500·[rot < 0.1]``). Upstream draws one
    start rotation for both cubes, one goal rotation for both goals and one joint noise for both
    hands; here each cube, goal and hand draws its own (`Task.sample_reset`, `Task.sample_goal_quat`).
    Upstream draws the goal markers at the targets, inside the cubes; here they float 0.12 m above
    (`RE_ORIENTATION_MARKER_OFFSET`, only the drawing moves). The cube is gymnasium-robotics' 0.05 m
    block (density 567) standing in for ``cube_multicolor.urdf``, as in ShadowHand. Scene-wide choices
    are in `sim.hands`.
    """

    name = "ReOrientation"

    @classmethod
    def default_config(cls) -> TaskConfig:
        marker = RE_ORIENTATION_MARKER_OFFSET
        return TaskConfig(
            hands=(
                HandPlacement("R/", (0.0, 0.0, 0.5)),
                HandPlacement("L/", (0.0, -1.15, 0.5), (0.0, 0.0, np.pi)),
            ),
            objects=(
                ObjectSlot("cube", (0.0, -0.39, 0.6), (0.0, -0.39, 0.56), marker_offset=marker),
                ObjectSlot("cube", (0.0, -0.76, 0.6), (0.0, -0.76, 0.56), marker_offset=marker),
            ),
            episode_length=600,
            dof_noise=0.2,
            pos_noise=0.01,
        )

    def evaluate(self, st: BatchState) -> StepResult:
        d, rot, pos, _ = self.goal_errors(st)
        reached = self._get_success(d, rot)
        return StepResult(
            reward=self._get_reward(d, rot, st),
            success=reached,
            terminated=self._get_terminated(pos, st),
            goal_reached=reached,
        )

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        return rewards.re_orientation_reward(d[:, 0], rot[:, 0], d[:, 1], rot[:, 1], st.actions)

    def _get_success(self, d: F64, rot: F64) -> BOOL:
        return rewards.re_orientation_goal_reached(rot[:, 0], rot[:, 1])

    def _get_terminated(self, obj_pos: F64, st: BatchState) -> BOOL:
        return rewards.re_orientation_reset(obj_pos[:, 0, 2], obj_pos[:, 1, 2])
