"""ShadowHand: one fixed hand reorients a cube in its palm (IsaacGymEnvs ``ShadowHand``, the fork's
``bi-dexhands/tasks/shadow_hand.py``)."""

from __future__ import annotations

import numpy as np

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
