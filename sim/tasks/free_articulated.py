"""The free-floating articulated tasks: Pen (the fork's ``shadow_hand_pen.py``: two palm-down hands
pull the cap off a pen lying on the table) and Scissors (``shadow_hand_scissors.py``: they open a pair
of scissors by its ring handles), with the objects of `sim.articulated`.

Unlike Switch and the doors (`sim.tasks.articulated`), the object is loose: its root body has a free
joint, so the first 13 object columns are its live pose (xyzw), linear velocity and 0.2·angular
velocity (world), as for a free object, and reset puts it back at its start pose at rest. What the
hands must move is still one joint in ``qpos`` (the cap's slide, the second blade's hinge), and each
hand's fingertip distance ``fd`` is measured to its own task point (a ``framepos`` sensor): hand 0
(``R/``, on +y) to point 0, hand 1 to point 1. There is no `ObjectSlot` and no goal marker: the fork's
goal object is parked 10 m above the scene and its block is commented out of the observations.

Common deviations, besides those of `sim.tasks.articulated` (the position-actuated base with
CatchUnderarm's force limits ≤ 83 N, ≤ 8.3 N·m: TASKS.md lists no scales for these tasks; friction 1,
MuJoCo taking the larger of a pair's values; the hand root position being the mount's; base reach
0.3 m per axis as the table tasks):
- the objects are primitives on a slide or hinge (`sim.articulated`), not the PartNet-Mobility
  meshes, so the task points are where our geometry puts them (each task's docstring) and the object
  orientation is that of our frame (the fork's start euler belongs to the mesh's frame);
- the object starts resting on the table (the fork's spawn heights belong to the meshes' frames).
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from sim import rewards
from sim.articulated import SCISSORS_HALF_T, SCISSORS_START, add_pen, add_scissors
from sim.tasks.articulated import ArticulatedTask
from sim.tasks.base import BOOL, F64, BatchState, StepResult, TaskConfig
from sim.tasks.catch import free_hand
from sim.tasks.observations import Segment, free_joint_state_segments
from sim.tasks.table import TABLE_HEIGHT


class FreeArticulatedTask(ArticulatedTask):
    """Two palm-down hands and a loose articulated object ``object_name`` with two task points.

    Subclasses give `object_name`, `point_names`, `joint_names`, `start_angles`, `add_object_to`
    and the hooks `_free_reward`, `_free_score` and `_free_terminated` (from the fingertip distances,
    the points' world positions and the joint positions). Observations 417: hands 2 × 199, the
    object root's pose/linvel/0.2·angvel 13, point 0 3, point 1 3. Actions 52.
    """

    object_name: ClassVar[str] = ""
    object_pos: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.0)
    object_quat: ClassVar[tuple[float, float, float, float]] = (1.0, 0.0, 0.0, 0.0)
    episode_steps: ClassVar[int] = 0
    """The episode length (control steps)."""
    # set by `bind`
    root_qadr: int
    root_vadr: int

    @classmethod
    def default_config(cls) -> TaskConfig:
        euler = (np.pi, 0.0, 1.57)
        return TaskConfig(
            hands=(
                free_hand("R/", (0.55, 0.2, 0.8), euler, pos_range=cls.base_reach),
                free_hand("L/", (0.55, -0.2, 0.8), euler, pos_range=cls.base_reach),
            ),
            objects=(),
            episode_length=cls.episode_steps,
            table=(0.5, 1.0, TABLE_HEIGHT),
        )

    def add_object_to(self, scene: mujoco.MjSpec) -> None:
        """Add the object ``object_name`` at `object_pos` / `object_quat` to ``scene``."""
        raise NotImplementedError

    def build_spec(self) -> mujoco.MjSpec:
        scene = super().build_spec()
        self.add_object_to(scene)
        return scene

    def bind(self, model: mujoco.MjModel) -> None:
        joint = model.joint(f"{self.object_name}:joint").id
        self.root_qadr = int(model.jnt_qposadr[joint])
        self.root_vadr = int(model.jnt_dofadr[joint])
        super().bind(model)

    def object_root_pose(self, qpos: F64) -> tuple[F64, F64]:
        """The object root's position ``[N, 3]`` and wxyz orientation ``[N, 4]``."""
        a = self.root_qadr
        return qpos[:, a : a + 3], qpos[:, a + 3 : a + 7]

    def _object_obs(self) -> list[Segment]:
        sens = self._src["sens"]
        return free_joint_state_segments(self._src, self.root_qadr, self.root_vadr) + [
            Segment("lin", self.s_points[0] + sens),
            Segment("lin", self.s_points[1] + sens),
        ]

    def evaluate(self, st: BatchState) -> StepResult:
        pts = self.points(st.sensordata)
        fd = self.finger_distances(st, pts)
        q = self.joint_angles(st.qpos)
        score = self._free_score(pts, q)
        return StepResult(
            reward=self._free_reward(fd, pts, q),
            success=score >= 1.0,
            terminated=self._free_terminated(fd, q),
            goal_reached=np.zeros(st.qpos.shape[0], dtype=bool),
            score=score,
        )

    def _free_reward(self, fd: F64, pts: F64, q: F64) -> F64:
        raise NotImplementedError

    def _free_score(self, pts: F64, q: F64) -> F64:
        raise NotImplementedError

    def _free_terminated(self, fd: F64, q: F64) -> BOOL:
        """Either hand's ``fd ≥ reset_fd``."""
        return np.any(fd >= self.reset_fd, axis=1)


PEN_QUAT = (0.0, 0.0, 0.0, 1.0)
"""The pen turned π about z: the cap, which slides along the pen's −y, is on +y (hand 0's side) and
comes off towards +y."""
PEN_POS = (0.0, 0.0, TABLE_HEIGHT + 0.015)
"""The pen's frame, its capsules (radius 0.015 m) lying on the table at the fork's (0, 0)."""


class Pen(FreeArticulatedTask):
    """Pull the cap off the pen with both hands (fork ``shadow_hand_pen``; seen).

    - Table 0.5 × 1.0 × 0.6 m. Hands at (0.55, ±0.2, 0.8), euler (π, 0, 1.57): palms down, fingers
      along −x; free bases. The pen (`sim.articulated.add_pen`: barrel and cap capsules of radius
      0.015 m, 0.29 m long closed, density 500, 0.11 kg) lies along y on the table at (0, 0, 0.615),
      its cap on +y on a slide 0..0.492 m (closed at reset) that opens towards +y.
    - Task points: ``hR`` on the cap (cap frame − 0.1 m along the pen's y, world y +0.09 closed), hand
      0's; ``hL`` on the barrel (pen frame + 0.07 m along its y, world y −0.07), hand 1's. They are
      0.16 m apart closed, and ``‖hR − hL‖ = 0.16 + q`` with the cap slid ``q`` m out.
    - Actions 52. Observations 417: hands 2 × 199, the pen's pose/linvel/0.2·angvel 13, cap point 3,
      barrel point 3.
    - Reward ``exp(−10·fd_R) + exp(−10·fd_L) + [fd_R < 0.75 ∧ fd_L < 0.75]·(5·‖hR − hL‖ − 0.8)``.
      Success (latched) ``5·‖hR − hL‖ > 1.5``, i.e. the cap slid more than 0.14 m. Reset when either
      ``fd ≥ 1.5`` or after 125 steps.

    Deviations (besides the module's): the geometry is ours, made so that the fork's constant 0.8
    holds (the pull term is 0 for the closed pen) and its offsets (−0.1 m on the cap, +0.07 m on the
    body) are kept; which point is whose follows the side (the cap on hand 0's +y). The pen is loose on
    the table as TASKS.md states (one stored version of the fork's file sets
    ``fix_base_link=True`` for it). Physics tuning: cap slide damping 1 N·s/m, frictionloss 0.5 N and
    a harder limit, so the cap stays put when the pen is knocked and comes off under a pull; the pen's
    contacts with the table and floor have friction 0.3 (`sim.articulated.PEN_TABLE_FRICTION`), the
    fingers' 1. With one friction for both, fingers pressing on the lying pen press it onto the
    table as hard and cannot drag the cap at all; with 0.3 a press-and-drag moves it, and since the
    table then holds the pen (~0.3 N) less than the slide's friction, a cap pulled by one hand drags
    the whole pen along unless the other hand holds the barrel.
    """

    name = "Pen"
    reset_fd = rewards.PEN_RESET_FD
    episode_steps = 125
    object_name = "pen"
    object_pos = PEN_POS
    object_quat = PEN_QUAT
    point_names = ("pen:point0", "pen:point1")
    joint_names = ("pen:slide",)

    def add_object_to(self, scene: mujoco.MjSpec) -> None:
        add_pen(scene, self.object_name, self.object_pos, self.object_quat)

    def _free_reward(self, fd: F64, pts: F64, q: F64) -> F64:
        dist = np.linalg.norm(pts[:, 0] - pts[:, 1], axis=-1)
        return rewards.pen_reward(fd[:, 0], fd[:, 1], dist)

    def _free_score(self, pts: F64, q: F64) -> F64:
        dist = np.linalg.norm(pts[:, 0] - pts[:, 1], axis=-1)
        return rewards.pen_success(dist).astype(np.float64)


SCISSORS_POS = (0.0, 0.0, TABLE_HEIGHT + SCISSORS_HALF_T)
"""The scissors' frame (the pivot, at the lower blade's mid-height), lying on the table at the
fork's (0, 0)."""


class Scissors(FreeArticulatedTask):
    """Open the scissors by their two ring handles (fork ``shadow_hand_scissors``; seen).

    - Table 0.5 × 1.0 × 0.6 m. Hands at (0.55, ±0.2, 0.8), euler (π, 0, 1.57): palms down, fingers
      along −x; free bases. The scissors (`sim.articulated.add_scissors`: two box blades 0.16 m long
      along −x from the pivot, arms to two square rings, 0.08 m outside with a 0.06 m hole, 0.016 m
      tall, 0.17 kg) lie flat on the table, the pivot at (0, 0, 0.604), the rings towards the hands.
      The upper half turns on a vertical hinge in [−0.597, 0.4] rad, −0.59 (closed) at reset.
    - Task points: the ring centres, hand 0's at (0.14, 0.05) (the lower half's ring, on +y), hand
      1's at (0.14, −0.05) closed (the upper half's ring, which swings towards −y as ``q`` grows).
    - Actions 52. Observations 417: hands 2 × 199, the scissors' pose/linvel/0.2·angvel 13, ring
      point 0 3, ring point 1 3.
    - Reward ``2 + up_rew − fd_R − fd_L`` with ``up_rew = [fd_R < 0.7 ∧ fd_L < 0.7]·5·(0.59 + q)``.
      Success (latched) ``q > −0.3`` (the blades 0.297 rad apart). Reset when ``up_rew < −0.5``,
      either ``fd ≥ 1.75``, or after 150 steps.

    Deviations (besides the module's): the geometry is ours; the fork's handle points (the link +
    (0.2, 0, −0.1) and + (0.15, 0, 0.1) in the mesh's frames) become the ring centres, and which ring
    is whose follows the side. The fork's ``up_rew < −0.5`` reset is kept as written, though within
    the hinge's range ``up_rew ≥ 5·(0.59 − 0.597) = −0.035``, so it never fires. Hinge damping
    0.01 N·m·s/rad, frictionloss 0.005 N·m, armature 0.001 and a harder limit (chosen so the blades
    stay as they are left and a ring moves under a finger's push); density 1000.
    """

    name = "Scissors"
    reset_fd = rewards.SCISSORS_RESET_FD
    episode_steps = 150
    object_name = "scissors"
    object_pos = SCISSORS_POS
    point_names = ("scissors:point0", "scissors:point1")
    joint_names = ("scissors:hinge",)
    start_angles = (SCISSORS_START,)

    def add_object_to(self, scene: mujoco.MjSpec) -> None:
        add_scissors(scene, self.object_name, self.object_pos, self.object_quat)

    def _free_reward(self, fd: F64, pts: F64, q: F64) -> F64:
        return rewards.scissors_reward(fd[:, 0], fd[:, 1], q[:, 0])

    def _free_score(self, pts: F64, q: F64) -> F64:
        return rewards.scissors_success(q[:, 0]).astype(np.float64)

    def _free_terminated(self, fd: F64, q: F64) -> BOOL:
        up = rewards.scissors_up_rew(fd[:, 0], fd[:, 1], q[:, 0])
        return super()._free_terminated(fd, q) | (up < rewards.SCISSORS_RESET_UP)
