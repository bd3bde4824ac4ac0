"""SwingCup (upstream ``shadow_hand_swing_cup.py``; optional, not among the paper's seen or unseen
tasks, `sim.registry.OPTIONAL_TASKS`): two hands take a cup on a small table by its two handles and
turn it half a turn about the vertical, with the cup of `sim.vessels.add_cup`.

The cup is loose (a free root body), as in `sim.tasks.free_articulated`, whose observation assembly
and fingertip distances this task reuses: the first 13 object columns are the cup's live pose (xyzw),
linear velocity and 0.2·angular velocity, then the two handle points. Hand 0 (``R/``, on +y) measures
its ``fd`` to handle 0 (on +y at reset), hand 1 to handle 1.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim import rewards
from sim import rotations as R
from sim.tasks.base import BatchState, StepResult, TaskConfig
from sim.tasks.catch import free_hand
from sim.tasks.free_articulated import FreeArticulatedTask
from sim.tasks.table import TABLE_HEIGHT
from sim.vessels import add_cup

SWING_CUP_TABLE = (0.3, 0.3, TABLE_HEIGHT)
"""The fork's table: 0.3 × 0.3 m, 0.6 m tall."""
SWING_CUP_POS = (0.0, 0.0, TABLE_HEIGHT)
"""The cup's frame (its bottom centre) on the table top at the fork's (0, 0, 0.6)."""
_w, _x, _y, _z = (float(v) for v in R.quat_from_euler_zyx(0.0, 0.0, 1.57))
SWING_CUP_QUAT = (_w, _x, _y, _z)
"""The cup's start orientation, the fork's euler (0, 0, 1.57): its handles (local ±x) on world ±y."""
SWING_CUP_GOAL_QUAT = R.quat_from_angle_axis(1.5 * np.pi, np.array([0.0, 0.0, 1.0]))
"""The fork's goal orientation (wxyz): 1.5π about z, i.e. the start turned by π (either way)."""


class SwingCup(FreeArticulatedTask):
    """Turn the cup half a turn about z by its two handles (upstream ``shadow_hand_swing_cup``; optional).

    - Table 0.3 × 0.3 × 0.6 m. Hands at (0.35, ±0.2, 0.8), euler (π, ±1.57, 1.57): fingers along −x,
      palms facing each other, above the table's +x edge; free bases, reach 0.3 m / 0.5 rad,
      CatchUnderarm's force limits. The cup (`sim.vessels.add_cup`: a cylinder of radius 0.045 m,
      0.12 m tall, and two bar handles 0.085 m from its axis; density 500, 0.39 kg, gravity on)
      stands loose on the table, its frame (bottom centre) at (0, 0, 0.6), euler (0, 0, 1.57), so
      that handle 0 is at (0, +0.085, 0.66) (hand 0's side) and handle 1 at (0, −0.085, 0.66).
    - Goal orientation (the fork's): 1.5π about z, the start turned by π; ``rot`` is the cup's
      rotation error to it (`sim.rotations.rotation_distance`), π at reset.
    - Actions 52. Observations 417: hands 2 × 199, the cup's pose/linvel/0.2·angvel 13, handle
      point 0 3, handle point 1 3.
    - Reward ``−fd_R − fd_L + [fd_R < 0.4 ∧ fd_L < 0.4]·(5/(|rot| + 0.1) − 1)`` with ``fd_X`` hand X's
      fingertip distance to its handle point. Success (latched) ``rot < 0.785``: the cup turned
      more than 135° either way (and less than 225°). Reset when the cup's frame is at z ≤ 0.3 (off
      the table) or after 300 steps; no reset on ``fd``, as upstream.

    Deviations (besides those of `sim.tasks.free_articulated`): the cup is ours (primitives, not
    the PartNet-Mobility mesh), with the handle points at the bars' centres (the fork's are its
    links' origins + 0.062 m along x and + 0.06 m along z, in the mesh's frames); which handle is
    whose follows the side. TASKS.md calls the cup's base fixed, but the upstream file sets
    ``fix_base_link=False`` for it, and a welded cup could not turn, so the cup is loose on the
    table as upstream. The URDF's prismatic joint is left out (the task never reads it). The fork's
    goal object (a second cup parked 11 m up) is not built and has no observation columns
    (upstream's are commented out). The turning term's numerator 5 is TASKS.md's (upstream's code
    multiplies ``1/(|rot| + 0.1)`` by the config's ``rot_reward_scale``).
    """

    name = "SwingCup"
    episode_steps = 300
    object_name = "cup"
    object_pos = SWING_CUP_POS
    object_quat = SWING_CUP_QUAT
    point_names = ("cup:point0", "cup:point1")

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                free_hand("R/", (0.35, 0.2, 0.8), (np.pi, 1.57, 1.57), pos_range=cls.base_reach),
                free_hand("L/", (0.35, -0.2, 0.8), (np.pi, -1.57, 1.57), pos_range=cls.base_reach),
            ),
            objects=(),
            episode_length=cls.episode_steps,
            table=SWING_CUP_TABLE,
        )

    def add_object_to(self, scene: mujoco.MjSpec) -> None:
        add_cup(scene, self.object_name, self.object_pos, self.object_quat)

    def cup_rotation(self, qpos: np.ndarray) -> np.ndarray:
        """The cup's rotation error ``rot`` to `SWING_CUP_GOAL_QUAT`, ``[N]`` (rad)."""
        _, quat = self.object_root_pose(qpos)
        return R.rotation_distance(quat, SWING_CUP_GOAL_QUAT)

    def evaluate(self, st: BatchState) -> StepResult:
        pts = self.points(st.sensordata)
        fd = self.finger_distances(st, pts)
        pos, _ = self.object_root_pose(st.qpos)
        rot = self.cup_rotation(st.qpos)
        success = rewards.swing_cup_success(rot)
        return StepResult(
            reward=rewards.swing_cup_reward(fd[:, 0], fd[:, 1], rot),
            success=success,
            terminated=rewards.swing_cup_reset(pos[:, 2]),
            goal_reached=np.zeros(st.qpos.shape[0], dtype=bool),
            score=success.astype(np.float64),
        )
