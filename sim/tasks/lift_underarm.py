"""LiftUnderarm: both hands take the pot by its handles and lift it 0.4 m (the fork's
``shadow_hand_lift_underarm.py``)."""

from __future__ import annotations

import numpy as np

from sim import rewards
from sim import rotations as R
from sim.tasks.base import BOOL, F64, BatchState, ObjectSlot, Task, TaskConfig
from sim.tasks.catch import free_hand
from sim.tasks.observations import Segment, object_point_segment, object_state_segments
from sim.vessels import POT_HANDLE_OFFSETS

TABLE_SIZE = (0.3, 0.3, 0.4)
TABLE_CENTER = (0.0, -0.6)
POT_START = (0.0, -0.6, 0.45)
POT_GOAL = (0.0, -0.6, 0.85)


class LiftUnderarm(Task):
    """Lift the pot by its two handles to 0.4 m above its start (fork ``shadow_hand_lift_underarm``).

    - Hands: H0 (0, 0.05, 0.45), H1 (0, −1.25, 0.45) turned π about z, both palm up with the fingers
      towards the pot; free bases, the fork's transition scale 0.25 (≤ 417 N) and orientation scale
      1 (≤ 16.7 N·m). Table 0.3 × 0.3 × 0.4 m centred at (0, −0.6).
    - Pot (`sim.vessels`: cylinder r 0.1 m, 0.12 m tall, two box handles, density 1000, ~4 kg) at
      (0, −0.6, 0.45) standing on the table, goal (0, −0.6, 0.85). Handle points: pot + R·(0, ±0.15,
      0.06); the right one (+y) belongs to hand 0, the left one to hand 1.
    - Actions 52. Observations 417: hands 2 × 199, pot pose/linvel/0.2·angvel 13, right handle
      point 3, left handle point 3.
    - Reward ``0.2 − d_R − d_L + [d_R < 0.08 ∧ d_L < 0.08]·3·(0.385 − d)`` with ``d_X`` the palm
      point (``hand_pos``) to handle distance and ``d`` the pot's distance to its goal. Success
      (latched) ``d < 0.05``. Reset when the pot's z ≤ 0.3, either ``d_X ≥ 0.2``, or after 500 steps.
    - PPO: the paper's rollout 20 steps, 10 epochs (``worker.training.ppo.config.TASK_OVERRIDES``);
      the fork's ``lift_config.yaml`` also sets γ 0.998, MLP [1024, 512, 512], init noise 1.0.

    Deviations: the position-actuated base (`sim.tasks.catch`) with a reach of 0.5 m per axis
    (the catch family's 0.1 m cannot lift the pot 0.4 m); the pot is primitives without the mesh's
    lid (`sim.vessels`); friction 1 for pot, table and hands (the fork sets 3 on pot and table);
    the hand root position is the mount's.
    """

    name = "LiftUnderarm"

    @classmethod
    def default_config(cls) -> TaskConfig:
        reach = 0.5
        return TaskConfig(
            hands=(
                free_hand("R/", (0.0, 0.05, 0.45), (0.0, 0.0, 0.0), 0.25, 1.0, pos_range=reach),
                free_hand("L/", (0.0, -1.25, 0.45), (0.0, 0.0, np.pi), 0.25, 1.0, pos_range=reach),
            ),
            objects=(ObjectSlot("pot", POT_START, POT_GOAL, rotation="none"),),
            episode_length=500,
            table=TABLE_SIZE,
            table_center=TABLE_CENTER,
        )

    def _obs_dim(self) -> int:
        return sum(self._hand_obs_sizes()) + 13 + 3 * len(POT_HANDLE_OFFSETS)

    def _obs_segments(self) -> list[Segment]:
        segs: list[Segment] = []
        for h in range(self.n_hands):
            segs += self._hand_segments(h)
        ix, src = self.index, self._src
        handles = [object_point_segment(ix, src, 0, offset) for offset in POT_HANDLE_OFFSETS]
        return segs + object_state_segments(ix, src, 0) + handles

    def handle_points(self, qpos: F64) -> F64:
        """The right and left handle points, ``[N, 2, 3]``."""
        pos, quat = self.object_pose(qpos)
        offsets = np.array(POT_HANDLE_OFFSETS)  # [2, 3]
        q = np.broadcast_to(quat[:, :1], (quat.shape[0], 2, 4))
        return pos[:, :1] + R.quat_rotate(q, np.broadcast_to(offsets, (quat.shape[0], 2, 3)))

    def handle_distances(self, st: BatchState) -> F64:
        """Each hand's palm point to its handle, ``[N, 2]`` (hand 0 to the right handle)."""
        return np.linalg.norm(self.palm_points(st.sensordata) - self.handle_points(st.qpos), axis=-1)

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        dh = self.handle_distances(st)
        return rewards.lift_underarm_reward(dh[:, 0], dh[:, 1], d[:, 0])

    def _get_success(self, d: F64, rot: F64) -> BOOL:
        return rewards.lift_underarm_success(d[:, 0])

    def _get_terminated(self, obj_pos: F64, st: BatchState) -> BOOL:
        far = np.any(self.handle_distances(st) >= rewards.LIFT_RESET_HANDLE_DIST, axis=1)
        return (obj_pos[:, 0, 2] <= rewards.LIFT_RESET_Z) | far
