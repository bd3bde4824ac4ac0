"""The free-floating articulated tasks: Pen (the fork's ``shadow_hand_pen.py``: two palm-down hands
pull the cap off a pen lying on the table), Scissors (``shadow_hand_scissors.py``: they open a pair
of scissors by its ring handles) and BottleCap (``shadow_hand_bottle_cap.py``: hand 1 holds a bottle,
hand 0 unscrews its cap), with the objects of `sim.articulated`.

Unlike Switch and the doors (`sim.tasks.articulated`), the object is loose: its root body has a free
joint, so the first 13 object columns are its live pose (xyzw), linear velocity and 0.2·angular
velocity (world), as for a free object, and reset puts it back at its start pose at rest. What the
hands must move is in ``qpos`` (the cap's slide, the second blade's hinge, the bottle cap's slide and
hinge). For Pen and Scissors each hand's fingertip distance ``fd`` is measured to its own task point
(a ``framepos`` sensor): hand 0 (``R/``, on +y) to point 0, hand 1 to point 1; BottleCap has its own
terms (its docstring). There is no `ObjectSlot` and no goal marker: the fork's goal object is parked
10 m above the scene and its block is commented out of the observations.

Common deviations, besides those of `sim.tasks.articulated` (the position-actuated base with
CatchUnderarm's force limits ≤ 83 N, ≤ 8.3 N·m: TASKS.md lists no scales for these tasks; friction 1,
MuJoCo taking the larger of a pair's values; the hand root position being the mount's; base reach
0.3 m per axis as the table tasks):
- the objects are primitives on slides and hinges (`sim.articulated`), not the PartNet-Mobility
  meshes, so the task points are where our geometry puts them (each task's docstring) and the object
  orientation is that of our frame (the fork's start euler belongs to the mesh's frame; BottleCap
  keeps it, its bottle's axis being where the fork's is);
- Pen's and Scissors' objects start resting on the table (the fork's spawn heights belong to the
  meshes' frames); BottleCap's bottle starts in hand 1's palm.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim import rewards
from sim import rotations as R
from sim.articulated import SCISSORS_HALF_T, SCISSORS_START, add_bottle, add_pen, add_scissors
from sim.tasks.articulated import ArticulatedTask
from sim.tasks.base import BOOL, F64, BatchState, ResetSample, StepResult, TaskConfig
from sim.tasks.catch import free_hand
from sim.tasks.observations import Segment, free_joint_state_segments
from sim.tasks.table import TABLE_HEIGHT, palm_down_hands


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
        return TaskConfig(
            hands=palm_down_hands(cls.base_reach),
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


BOTTLE_GRASP: dict[str, float] = {
    "THJ4": -1.04, "THJ3": 1.2, "THJ0": -1.57,
    **{f"{f}FJ{j}": 1.0 for f in "FMRL" for j in (2, 1)},
    **{f"{f}FJ0": 1.0 * 0.00805 / 0.00705 for f in "FMRL"},
}  # fmt: skip
"""Hand 1's finger joints at reset (rad; the others 0): the fork's thumb (THJ4 −1.04, THJ3 1.2, THJ0
−1.57) across the bottle and the four fingers' J2 and J1 at 1.0 rad around it, each J0 at J1·0.00805 /
0.00705 (where the coupling tendon ``T_*J1c`` holds it)."""
BOTTLE_POS = (0.034, -0.62, 0.479)
"""The bottle frame at reset: hand 1's palm point (0.008, −0.62, 0.456) + 0.035 m along the palm's
normal, so that the bottle's side (radius 0.03 m) lies on the palm."""
BOTTLE_EULER = (0.0, -0.7, 0.0)
"""The bottle's start euler (the fork's): its axis (−0.64, 0, 0.77), along the lateral axis of hand
1's palm (tilted 0.87 rad about y), the cap up and towards −x."""
_w, _x, _y, _z = (float(v) for v in R.quat_from_euler_zyx(*BOTTLE_EULER))
BOTTLE_QUAT = (_w, _x, _y, _z)
"""`BOTTLE_EULER` as a wxyz quaternion."""


class BottleCap(FreeArticulatedTask):
    """Unscrew the cap of the bottle held in hand 1 with hand 0's fingers (fork ``shadow_hand_bottle_cap``; seen).

    - No table. Hand 0 (``R/``) at (0, −1.05, 0.5), euler (0.5, π, π): palm down, fingers along +y
      and 0.5 rad up, over the cap; hand 1 (``L/``) at (0, −0.25, 0.45), euler (0, 0.87, 0): palm
      up, fingers along −y, turned 0.87 rad about y so that the palm faces up and +x (50° from
      level). Free bases, reach 0.3 m / 0.5 rad, CatchUnderarm's force limits.
    - The bottle (`sim.articulated.add_bottle`: a body cylinder of radius 0.03 m, 0.16 m long,
      centred on its frame, a neck, and a cap cylinder of radius 0.022 m, 0.04 m tall, centred 0.15 m
      up its axis; 0.15 kg + 0.018 kg, gravity on) lies across hand 1's palm at `BOTTLE_POS`, euler
      (0, −0.7, 0), its axis along the palm's lateral axis, the cap up and towards −x, near hand 1's
      thumb. The cap turns on a continuous hinge about the axis and rises on a slide 0..0.064 m
      along it, tied by a thread: ``slide = 0.02·hinge`` (m, rad; counter-clockwise seen from above
      lifts). Closed at reset, hand 1's fingers around the bottle (`BOTTLE_GRASP`).
    - Task points: ``bottle`` the bottle's root (frame origin); ``cap`` the root + 0.15 m along its
      axis (fixed to the bottle: the closed cap's centre); ``cap_up`` the cap frame's origin, which is
      the bottle's root when closed, so ``‖cap_up − bottle‖`` is the cap's lift along the axis.
    - Actions 52. Observations 420: hands 2 × 199, the bottle's pose/linvel/0.2·angvel 13, bottle
      point 3, cap point 3, cap-up point 3.
    - Reward ``2 − fd_cap − ‖L_palm − bottle‖ + [fd_cap ≤ 0.3]·30·‖cap_up − bottle‖`` with ``fd_cap``
      hand 0's fingertip distance to the cap point and ``L_palm`` hand 1's palm point. Success
      (latched) ``‖cap_up − bottle‖ > 0.03`` (the cap lifted 0.03 m, turned 1.5 rad). Reset when
      the cap point's z ≤ 0.5, hand 0's palm point is ≥ 0.5 m from the cap point, hand 1's is
      ≥ 0.2 m from the bottle, or after 125 steps.

    Deviations (besides the module's):
    - The geometry is ours (the fork's PartNet-Mobility bottle has its own frames). TASKS.md gives
      ``cap_up`` as rigid body 55 (the cap link) and no offset for the bottle point; here the bottle
      point is the root and the cap frame sits at the root when closed, so ``‖cap_up − bottle‖`` is
      the slide's travel and a 0.03 m lift is the success. The bottle's start position is ours, on
      hand 1's palm (the fork's "H0 + (0, 0.45, 0)" = (0, −0.6, 0.5) belongs to the mesh's frame);
      its euler is the fork's.
    - The thread: the URDF's slide and hinge are independent joints (the cap could rise without
      turning); here an equality ties them (impedance 0.99-0.999, `sim.articulated.BOTTLE_THREAD_SOLIMP`)
      so that the cap rises only as it turns, 0.02 m/rad (success after 1.5 rad, one finger stroke
      of ~0.03 m along the rim; at the slide's end, 0.064 m, after 3.2 rad, where the slide's limit
      stops the turning). With the hinge's dry friction 0.005 N·m (0.23 N at the rim) the cap stays
      put when touched, and a lifted cap stays up (its weight along the axis, 0.14 N, gives
      0.003 N·m through the thread; it creeps < 3 mm in 120 steps). A thread this steep is not
      self-locking: a straight pull along the axis above ~0.4 N (the friction's 0.25 N plus the weight)
      also turns and lifts it (0.5 N: 0.018 m in 120 steps; 0.2 N: < 1 mm).
    - Hand 1's grasp at reset: the fork resets every hand joint to 0 (an open palm). Measured here
      (steps the bottle stayed within 0.2 m of hand 1's palm point): open palm held (the reset pose
      as targets) 18 steps, then the cap point fell below z 0.5 (the bottle slides down the tilted
      palm along its axis); open palm at zero action 14; the fork's thumb alone (THJ4 −1.04, THJ3 1.2,
      THJ0 −1.57) 21; that thumb with the fingers' J2 = J1 = 0.9 and the tendon-coupled J0 left at 0
      (inconsistent with J1) 19. With `BOTTLE_GRASP` (J0 consistent, J2 = J1 = 1.0) it stays the whole
      125 steps, 0.027-0.033 m from the palm point, under `hold_action` (the reset pose as targets)
      and under zero action (the fingers' targets then mid-range, still closed on the bottle; the
      bottle sinks ~0.035 m in the grip). 1.0 rad held with the bottle 0.030, 0.035 and 0.040 m off
      the palm point; 1.1 rad only at 0.030 (17 steps at 0.035), J1 1.2 at most 87 steps: tighter
      grasps push the bottle out at reset. Friction 2 instead of 1 on the bottle gave the same
      outcomes over 8 of these grasps. The contact pairs (condim, solref) and a level palm were not
      needed and are not changed. With the hold action plus N(0, σ) noise on all 52 actions each
      step, the bottle stays 76-125 steps at σ 0.05 and 41-65 at σ 0.1 (8 envs): a policy must keep
      the grasp.
    - Hand 1's own fingers can turn the cap: with every finger target at 0 (fingers opening) they
      turned it 1.7 rad (0.035 m up) in 120 steps. Success does not ask which hand lifted it (nor does
      the fork's); the reward's lift term does, through ``fd_cap ≤ 0.3``.
    """

    name = "BottleCap"
    episode_steps = 125
    object_name = "bottle"
    object_pos = BOTTLE_POS
    object_quat = BOTTLE_QUAT
    object_obs_dim = 22
    point_names = ("bottle:cap_point", "bottle:cap_up")
    joint_names = ("bottle:slide", "bottle:hinge")
    # set by `bind`
    grasp_qadr: NDArray[np.int64]
    grasp_q: F64

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                free_hand("R/", (0.0, -1.05, 0.5), (0.5, np.pi, np.pi), pos_range=cls.base_reach),
                free_hand("L/", (0.0, -0.25, 0.45), (0.0, 0.87, 0.0), pos_range=cls.base_reach),
            ),
            objects=(),
            episode_length=cls.episode_steps,
        )

    def add_object_to(self, scene: mujoco.MjSpec) -> None:
        add_bottle(scene, self.object_name, self.object_pos, self.object_quat)

    def bind(self, model: mujoco.MjModel) -> None:
        self.grasp_qadr = np.array(
            [model.jnt_qposadr[model.joint(f"L/robot0:{j}").id] for j in BOTTLE_GRASP], dtype=np.int64
        )
        self.grasp_q = np.array(list(BOTTLE_GRASP.values()))
        super().bind(model)

    def sample_reset(self, rng: np.random.Generator) -> ResetSample:
        sample = super().sample_reset(rng)
        sample.qpos[self.grasp_qadr] = self.grasp_q
        return sample

    def hold_action(self) -> F64:
        """The action ``[act_dim]`` that holds the reset pose: bases at their start, each finger
        actuator's target its joint's reset angle (hand 1's `BOTTLE_GRASP`, hand 0's 0 clipped
        to the actuator's range)."""
        assert self.model is not None
        m, ix = self.model, self.index
        qpos = self.sample_reset(np.random.default_rng(0)).qpos
        target = qpos[m.jnt_qposadr[m.actuator_trnid[ix.finger_act, 0]]]  # [n_hands, 20]
        lo, hi = ix.finger_lo, ix.finger_hi
        action = np.zeros(self.act_dim)
        action[self._finger_cols] = np.clip((2.0 * target - hi - lo) / (hi - lo), -1.0, 1.0)
        return action

    def _object_obs(self) -> list[Segment]:
        sens = self._src["sens"]
        root = self._src["qpos"] + self.root_qadr + np.arange(3)
        return free_joint_state_segments(self._src, self.root_qadr, self.root_vadr) + [
            Segment("lin", root),
            Segment("lin", self.s_points[0] + sens),
            Segment("lin", self.s_points[1] + sens),
        ]

    def bottle_points(self, st: BatchState) -> tuple[F64, F64, F64]:
        """The bottle, cap and cap-up points, each ``[N, 3]``."""
        pts = self.points(st.sensordata)
        bottle, _ = self.object_root_pose(st.qpos)
        return bottle, pts[:, 0], pts[:, 1]

    def evaluate(self, st: BatchState) -> StepResult:
        bottle, cap, cap_up = self.bottle_points(st)
        fd_cap = rewards.fingertip_distance(self.fingertip_points(st.sensordata)[:, 0], cap)
        palms = self.palm_points(st.sensordata)
        d_right = np.linalg.norm(palms[:, 0] - cap, axis=-1)
        d_left = np.linalg.norm(palms[:, 1] - bottle, axis=-1)
        lift = np.linalg.norm(cap_up - bottle, axis=-1)
        success = rewards.bottle_cap_success(lift)
        return StepResult(
            reward=rewards.bottle_cap_reward(fd_cap, d_left, lift),
            success=success,
            terminated=rewards.bottle_cap_reset(cap[:, 2], d_right, d_left),
            goal_reached=np.zeros(st.qpos.shape[0], dtype=bool),
            score=success.astype(np.float64),
        )
