"""HandOver: two fixed hands pass an egg from hand 0 to hand 1 (Bi-DexHands ``shadow_hand_over.py``)."""

from __future__ import annotations

import numpy as np

from sim.hands import HandPlacement
from sim.rewards import catch_reward, catch_success
from sim.tasks.base import BOOL, F64, BatchState, ObjectSlot, Task, TaskConfig


class HandOver(Task):
    """Throw the egg from the palm of hand 0 to the goal above the palm of hand 1.

    - Hands: H0 at (0, 0, 0.5), H1 at (0, −1, 0.5) turned π about z; both bases fixed.
    - Egg at (0, −0.39, 0.54) ± 0.01; goal (0, −0.64, 0.54), both orientations random.
    - Actions 40: 20 absolute finger targets per hand. Observations 398 (187 per hand + 24).
    - Reward ``exp(−0.2·(50·d + rot))``; success (latched) ``d < 0.03``; reset when the egg's
      z ≤ 0.2 or after 75 steps. Joints reset to ``0.2·U(lo, hi)``.

    Deviations: none in the rules. Physics is MuJoCo's soft contact (implicitfast, dt 1/120 s,
    2 substeps), not PhysX TGS; scene-wide choices (coupling tendons only, gravcomp, no
    hand-hand contact) are in `sim.hands`.
    """

    name = "HandOver"
    dist_scale = 50.0
    drop_z = 0.2

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                HandPlacement("R/", (0.0, 0.0, 0.5)),
                HandPlacement("L/", (0.0, -1.0, 0.5), (0.0, 0.0, np.pi)),
            ),
            objects=(ObjectSlot("egg", (0.0, -0.39, 0.54), (0.0, -0.64, 0.54)),),
            episode_length=75,
            dof_noise=0.2,
            pos_noise=0.01,
        )

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        return catch_reward(d[:, 0], rot[:, 0], self.dist_scale)

    def _get_success(self, d: F64, rot: F64) -> BOOL:
        return catch_success(d[:, 0])

    def _get_terminated(self, obj_pos: F64, st: BatchState) -> BOOL:
        return obj_pos[:, 0, 2] <= self.drop_z
