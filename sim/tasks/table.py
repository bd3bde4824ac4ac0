"""The table tasks: two palm-down free-base hands and two cubes on a static table (the fork's
``shadow_hand_push_block.py`` and ``shadow_hand_block_stack.py``).

Object 0 is the block on hand 0's (``R/``, "right") side, object 1 the block on hand 1's side; each
hand's fingertip distance ``fd`` (`sim.rewards.fingertip_distance`, fingertip points 0.02 m along the
distal bodies' z) is measured to its own block, as in Bi-DexHands.

Common deviations (both tasks):
- the position-actuated base of the catch family (`sim.tasks.catch`), here with a larger reach
  (`TableTask.base_reach`) because the hands must come down to the table and travel along it;
  force and torque limits are CatchUnderarm's (≤ 83 N, ≤ 8.3 N·m: TASKS.md lists no scales for
  these tasks);
- the cubes are the 0.05 m block of `sim.objects` (density 567, friction 1) standing in for
  ``cube_multicolor.urdf``, and they start resting on the table top (z = table + 0.025) with the
  identity orientation (the fork's start euler (1.57, 1.57, 0) is a symmetry of the cube); the
  fork's PushBlock spawns them at z = 0.6, half inside the table, for PhysX to push out;
- friction is 1 for table, cubes and hands (MuJoCo takes the larger of a pair's two values); the
  fork sets 0.2-1 per shape, which PhysX averages;
- observations are the fork's 428 columns, with Bi-DexHands' unused tail of ``obs_buf`` as zeros;
  the hand root position is the mount's, as in every task here (Bi-DexHands writes the palm point).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from sim import rewards
from sim.hands import HandPlacement
from sim.tasks.base import BOOL, F64, BatchState, ObjectSlot, StepResult, Task, TaskConfig
from sim.tasks.catch import free_hand
from sim.tasks.observations import (
    Segment,
    goal_pos_segment,
    object_pos_segment,
    object_state_segments,
    segment_width,
    zero_segment,
)

TABLE_HEIGHT = 0.6
CUBE_REST_Z = TABLE_HEIGHT + 0.025
"""Height of a 0.05 m cube's centre resting on the table."""


PALM_DOWN_EULER = (np.pi, 0.0, 1.57)
"""The table tasks' hand orientation: palms down, fingers along −x."""


def palm_down_hands(base_reach: float) -> tuple[HandPlacement, HandPlacement]:
    """The two free-base hands over the table at (0.55, ±0.2, 0.8), palms down (`PALM_DOWN_EULER`),
    hand 0 (``R/``) on +y; each base reaches ``base_reach`` m per axis."""
    return (
        free_hand("R/", (0.55, 0.2, 0.8), PALM_DOWN_EULER, pos_range=base_reach),
        free_hand("L/", (0.55, -0.2, 0.8), PALM_DOWN_EULER, pos_range=base_reach),
    )


class TableTask(Task):
    """Two hands, two blocks on a table; reward and success from fingertip distances and block poses.

    Subclasses give `_object_obs`, `_reward` and `_score` (and `fd_targets` where a hand's ``fd``
    is not to its own block); termination is ``fd ≥ reset_fd`` for either hand (plus the time-out).
    """

    object_obs_dim: ClassVar[int] = 30
    """Observation columns after the two hand blocks (Bi-DexHands' 428 − 398)."""
    reset_fd: ClassVar[float] = 1.2
    base_reach: ClassVar[float] = 0.3

    def _obs_dim(self) -> int:
        return sum(self._hand_obs_sizes()) + self.object_obs_dim

    def _object_obs(self) -> list[Segment]:
        raise NotImplementedError

    def _obs_segments(self) -> list[Segment]:
        segs: list[Segment] = []
        for h in range(self.n_hands):
            segs += self._hand_segments(h)
        objs = self._object_obs()
        used = sum(segment_width(seg) for seg in objs)
        return segs + objs + [zero_segment(self.object_obs_dim - used)]

    def fd_targets(self, obj_pos: F64) -> F64:
        """The point each hand's ``fd`` is measured to, ``[N, n_hands, 3]``: its own block."""
        return obj_pos

    def finger_distances(self, st: BatchState, obj_pos: F64) -> F64:
        """``fd`` of each hand to its target point (`fd_targets`), ``[N, n_hands]``."""
        tips = self.fingertip_points(st.sensordata)
        targets = self.fd_targets(obj_pos)
        return np.stack(
            [rewards.fingertip_distance(tips[:, h], targets[:, h]) for h in range(self.n_hands)], axis=1
        )

    def evaluate(self, st: BatchState) -> StepResult:
        d, _, pos, _ = self.goal_errors(st)
        fd = self.finger_distances(st, pos)
        score = self._score(d, pos)
        return StepResult(
            reward=self._reward(fd, d, pos),
            success=score >= 1.0,
            terminated=self._get_terminated(pos, st, fd),
            goal_reached=np.zeros(st.qpos.shape[0], dtype=bool),
            score=score,
        )

    def _reward(self, fd: F64, d: F64, obj_pos: F64) -> F64:
        raise NotImplementedError

    def _score(self, d: F64, obj_pos: F64) -> F64:
        raise NotImplementedError

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        pos, _ = self.object_pose(st.qpos)
        return self._reward(self.finger_distances(st, pos), d, pos)

    def _get_terminated(self, obj_pos: F64, st: BatchState, fd: F64 | None = None) -> BOOL:
        if fd is None:
            fd = self.finger_distances(st, obj_pos)
        return np.any(fd >= self.reset_fd, axis=1)


class PushBlock(TableTask):
    """Push each block back along the table to the goal on its own side (fork ``shadow_hand_push_block``).

    - Table 0.5 × 1.0 × 0.6 m. Hands at (0.55, ±0.2, 0.8), euler (π, 0, 1.57): palms down, fingers
      along −x; free bases. Blocks at (0, ±0.2, 0.625); goals (−0.2, ±0.2, 0.625): each block
      0.2 m straight back along −x.
    - Actions 52. Observations 428: hands 2 × 199, block 0 pose/linvel/0.2·angvel 13, block 0
      position 3, block 1 position 3, goal 1 (left) 3, goal 0 (right) 3, 5 zeros.
    - Reward (fork) ``0.2·(1.2 − fd_R) + 0.2·(1.2 − fd_L) + [fd_R ≤ 0.5 ∧ fd_L ≤ 0.5]·(5·exp(−2·(d_L + d_R)) − 2)``.
    - Success score 1 when both blocks are within 0.1 m of their goals, 0.5 when one is; latched as
      the episode's best (``info["success_score"]``); ``info["success"]`` is score 1. Reset when either
      ``fd ≥ 1.2`` or after 125 steps.

    Deviations (besides the module's): the fork latches the first nonzero score (0.5 then never 1) and
    gives 0.5 only for the left block; here the best score counts and either block alone gives 0.5, as
    TASKS.md states the rule. The fork's table is 1.0 m deep (x); TASKS.md's 0.5 m is used (the goals at
    x = −0.2 are on both). Base reach 0.3 m per axis: the fingertips start ~0.19 m above and
    ~0.08 m in front of (+x) the blocks and must push them 0.2 m along −x.
    """

    name = "PushBlock"
    reset_fd = rewards.PUSH_BLOCK_RESET_FD

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=palm_down_hands(cls.base_reach),
            objects=(
                ObjectSlot("cube", (0.0, 0.2, CUBE_REST_Z), (-0.2, 0.2, CUBE_REST_Z), rotation="none"),
                ObjectSlot("cube", (0.0, -0.2, CUBE_REST_Z), (-0.2, -0.2, CUBE_REST_Z), rotation="none"),
            ),
            episode_length=125,
            table=(0.5, 1.0, TABLE_HEIGHT),
        )

    def _object_obs(self) -> list[Segment]:
        ix, src = self.index, self._src
        return object_state_segments(ix, src, 0) + [
            object_pos_segment(ix, src, 0),
            object_pos_segment(ix, src, 1),
            goal_pos_segment(src, 1),
            goal_pos_segment(src, 0),
        ]

    def _reward(self, fd: F64, d: F64, obj_pos: F64) -> F64:
        return rewards.push_block_reward(fd[:, 0], fd[:, 1], d[:, 0], d[:, 1])

    def _score(self, d: F64, obj_pos: F64) -> F64:
        return rewards.push_block_score(d[:, 0], d[:, 1])


class BlockStack(TableTask):
    """Put hand 1's block on top of hand 0's, both at the table's centre (fork ``shadow_hand_block_stack``).

    - Table 0.5 × 1.0 × 0.6 m. Hands at (0, 0.6, 0.7) euler (π, 0, π) and (0, −0.6, 0.7) euler
      (π, 0, 0): palms down, fingers towards each other; free bases. Blocks at (0, ±0.1, 0.625).
      Stack targets: hand 1's block (top) → s1 = (0, 0, 0.675), hand 0's block (bottom) →
      s2 = (0, 0, 0.625).
    - Actions 52. Observations 428: hands 2 × 199, block 0 pose/linvel/0.2·angvel 13, block 1 the
      same 13, 4 zeros.
    - Reward ``1.5 − fd_R − fd_L + [fd_R < 0.5 ∧ fd_L < 0.5]·2·(0.24 − d1 − d2) +
      [d1 < 0.07 ∧ d2 < 0.07]·50·(0.05 − |s1z − z1|)`` with d1 the top block's distance to s1, d2
      the bottom block's to s2, z1 the top block's height. Success (latched) when the last term
      exceeds 1. Reset when either ``fd ≥ 0.75`` or after 250 steps.
    - PPO: the paper's epochs 2, minibatches 8, γ 0.9 (``worker.training.ppo.config.TASK_OVERRIDES``).

    Deviations (besides the module's): base reach 0.3 m per axis (the blocks must travel 0.1 m
    inwards and the top one 0.05 m up, with the hands starting ~0.1 m off the table).
    """

    name = "BlockStack"
    reset_fd = rewards.BLOCK_STACK_RESET_FD
    base_reach = 0.3
    s1_z: ClassVar[float] = CUBE_REST_Z + 0.05

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                free_hand("R/", (0.0, 0.6, 0.7), (np.pi, 0.0, np.pi), pos_range=cls.base_reach),
                free_hand("L/", (0.0, -0.6, 0.7), (np.pi, 0.0, 0.0), pos_range=cls.base_reach),
            ),
            objects=(
                ObjectSlot("cube", (0.0, 0.1, CUBE_REST_Z), (0.0, 0.0, CUBE_REST_Z), rotation="none"),
                ObjectSlot("cube", (0.0, -0.1, CUBE_REST_Z), (0.0, 0.0, cls.s1_z), rotation="none"),
            ),
            episode_length=250,
            table=(0.5, 1.0, TABLE_HEIGHT),
        )

    def _object_obs(self) -> list[Segment]:
        ix, src = self.index, self._src
        return object_state_segments(ix, src, 0) + object_state_segments(ix, src, 1)

    def _reward(self, fd: F64, d: F64, obj_pos: F64) -> F64:
        return rewards.block_stack_reward(fd[:, 0], fd[:, 1], d[:, 1], d[:, 0], obj_pos[:, 1, 2], self.s1_z)

    def _score(self, d: F64, obj_pos: F64) -> F64:
        return rewards.block_stack_success(d[:, 1], d[:, 0], obj_pos[:, 1, 2], self.s1_z).astype(np.float64)
