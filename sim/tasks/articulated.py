"""The articulated tasks: Switch (the fork's ``shadow_hand_switch.py``: two palm-down hands each
press the hinged button of its own switch) and the door tasks DoorOpenOutward, DoorOpenInward,
DoorCloseInward and DoorCloseOutward (``shadow_hand_door_*.py``: two hands open or close the two leaves
of a double door), with the objects of `sim.articulated`. DoorCloseOutward is optional: it is not
among the paper's seen or unseen tasks (`sim.registry.OPTIONAL_TASKS`).

The object is fixed to the world and has no free joint, so these tasks have no `ObjectSlot` and no
goal: what moves is a hinge angle in ``qpos``. Each hand's fingertip distance ``fd`` is measured to
its own task point (Bi-DexHands' "handle" point), read from that point's ``framepos`` sensor:
hand 0 (``R/``) to point 0 (the "right" one, on +y), hand 1 to point 1. `ArticulatedTask` reuses
`TableTask`'s observation assembly and ``fd``; the door tasks have no table.

Common deviations, besides those of `sim.tasks.table` (the position-actuated base with CatchUnderarm's
force limits ≤ 83 N, ≤ 8.3 N·m: TASKS.md lists no scales for these tasks; friction 1, MuJoCo taking
the larger of a pair's values; the hand root position being the mount's):
- the objects are primitives with hinges (`sim.articulated`), not the PartNet-Mobility meshes, so
  the task points are where our geometry puts them (each task's docstring);
- the first 13 object columns are the fixed base's pose and (zero) velocities, as in the fork,
  with the orientation of our object's frame (the fork's includes the mesh's mounting rotation);
- every reset puts the hinges back at their start angles; the fork's Switch writes no object joint
  state at reset, so there a switch pressed in one episode stayed pressed in the next.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from sim import rewards
from sim.articulated import INWARD, OUTWARD, add_door, add_switch
from sim.tasks.base import BOOL, F64, BatchState, ResetSample, StepResult, TaskConfig
from sim.tasks.catch import free_hand
from sim.tasks.observations import Segment, constant_segment
from sim.tasks.table import TableTask, palm_down_hands

SWITCH_TABLE_HEIGHT = 0.55
SWITCH_POS = ((0.0, 0.2, 0.65), (0.0, -0.2, 0.65))
"""The two switch frames (hand 0's on +y), the fork's object start points."""


class ArticulatedTask(TableTask):
    """Two hands and a fixed articulated object with two task points (one per hand).

    Subclasses give `point_names` (the point sensors of `sim.articulated`), `joint_names`,
    `base_pose`, optionally `start_angles`, and `_point_reward` / `_point_score` (both from the
    points' world positions). Observations: hands 2 × 199, the base's pose (xyzw) and zero
    velocities 13, point 0 3, point 1 3 (417). Termination is ``fd ≥ reset_fd`` for either hand
    (plus the time-out).
    """

    object_obs_dim = 19
    point_names: ClassVar[tuple[str, str]] = ("", "")
    joint_names: ClassVar[tuple[str, ...]] = ()
    base_pose: ClassVar[tuple[float, ...]] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    """World pose (x, y, z, qw, qx, qy, qz) of the object's fixed frame."""
    start_angles: ClassVar[tuple[float, ...]] = ()
    """Hinge angles at reset, one per `joint_names` (empty: all 0)."""
    # set by `bind`
    s_points: np.ndarray
    """``[2, 3]`` sensor columns of the two task points."""
    joint_qadr: np.ndarray
    """qpos addresses of the object's hinges, in `joint_names` order."""

    def bind(self, model: mujoco.MjModel) -> None:
        self.s_points = np.stack(
            [model.sensor_adr[model.sensor(n).id] + np.arange(3) for n in self.point_names]
        )
        self.joint_qadr = np.array(
            [model.jnt_qposadr[model.joint(n).id] for n in self.joint_names], dtype=np.int64
        )
        super().bind(model)

    def sample_reset(self, rng: np.random.Generator) -> ResetSample:
        sample = super().sample_reset(rng)
        if self.start_angles:
            sample.qpos[self.joint_qadr] = self.start_angles
        return sample

    def points(self, sensordata: F64) -> F64:
        """World positions of the two task points, ``[N, 2, 3]`` (hand 0's first)."""
        return sensordata[:, self.s_points]

    def joint_angles(self, qpos: F64) -> F64:
        """The object's hinge angles, ``[N, n_joints]``."""
        return qpos[:, self.joint_qadr]

    def _object_obs(self) -> list[Segment]:
        x, y, z, qw, qx, qy, qz = self.base_pose
        sens = self._src["sens"]
        return [
            constant_segment([x, y, z, qx, qy, qz, qw, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            Segment("lin", self.s_points[0] + sens),
            Segment("lin", self.s_points[1] + sens),
        ]

    def evaluate(self, st: BatchState) -> StepResult:
        pts = self.points(st.sensordata)
        fd = self.finger_distances(st, pts)
        score = self._point_score(pts)
        return StepResult(
            reward=self._point_reward(fd, pts),
            success=score >= 1.0,
            terminated=np.any(fd >= self.reset_fd, axis=1),
            goal_reached=np.zeros(st.qpos.shape[0], dtype=bool),
            score=score,
        )

    def _point_reward(self, fd: F64, pts: F64) -> F64:
        raise NotImplementedError

    def _point_score(self, pts: F64) -> F64:
        raise NotImplementedError

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        return self.evaluate(st).reward

    def _get_terminated(self, obj_pos: F64, st: BatchState, fd: F64 | None = None) -> BOOL:
        return self.evaluate(st).terminated


class Switch(ArticulatedTask):
    """Press both switches' buttons down (fork ``shadow_hand_switch``; seen).

    - Table 0.5 × 1.0 × 0.55 m. Hands at (0.55, ±0.2, 0.8), euler (π, 0, 1.57): palms down, fingers
      along −x; free bases. Switches (`sim.articulated.add_switch`) with their frames at
      (0, ±0.2, 0.65), each a hinged button 0..0.5585 rad, at rest at 0; hand 0's is on +y.
    - Actions 52. Observations 417: hands 2 × 199, switch 0's base pose/vel 13 (constant), button
      point 0 3, button point 1 3.
    - Reward (fork) ``2 − fd_R − fd_L + 50·(1.4 − (zR + zL))`` with ``fd_X`` hand X's fingertip
      distance to its own button point and ``zX`` that point's height. Success (latched)
      ``1.4 − (zR + zL) > 0.05``. Reset only after 125 steps (the fork's ``fd ≤ 0`` never happens).

    Deviations (besides the module's): the geometry is ours (`sim.articulated`), made so that the
    fork's constant 1.4 holds: each button point is at z 0.70 at rest (the reward's press term is
    0) and 0.0371 m lower pressed to the limit, so both pressed fully give 0.074 (success, +3.7
    reward) and one alone 0.037 (no success); the fork's point (button body + (−0.05 x, −0.02 y))
    belongs to the mesh's link frame, which we do not have. Hinge damping 0.02 N·m·s/rad,
    frictionloss 0.005 N·m and ``gravcomp`` on the button (chosen so that the button rests at zero
    action and a fingertip presses it easily), armature 0.01 and a harder limit (on the bare 21 g
    lever a hand's push sank it 0.1 rad past the limit). Base reach 0.3 m per axis as the table
    tasks (the fingertips start ~0.1 m above the buttons).
    """

    name = "Switch"
    reset_fd = float("inf")
    point_names = ("switch0:point", "switch1:point")
    joint_names = ("switch0:hinge", "switch1:hinge")
    base_pose = (*SWITCH_POS[0], 1.0, 0.0, 0.0, 0.0)

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=palm_down_hands(cls.base_reach),
            objects=(),
            episode_length=125,
            table=(0.5, 1.0, SWITCH_TABLE_HEIGHT),
        )

    def build_spec(self) -> mujoco.MjSpec:
        scene = super().build_spec()
        for k, pos in enumerate(SWITCH_POS):
            add_switch(scene, f"switch{k}", pos)
        return scene

    def _point_reward(self, fd: F64, pts: F64) -> F64:
        return rewards.switch_reward(fd[:, 0], fd[:, 1], pts[:, 0, 2], pts[:, 1, 2])

    def _point_score(self, pts: F64) -> F64:
        return rewards.switch_success(pts[:, 0, 2], pts[:, 1, 2]).astype(np.float64)


DOOR_POS = (0.0, 0.0, 0.6)
"""The door frame: centred on the world's x = y = 0 at the handles' height."""


class DoorTask(ArticulatedTask):
    """The double door of `sim.articulated.add_door`: hand 0 works the leaf on +y, hand 1 the one on −y.

    Subclasses set `inward`, `base_pose`, `start_angles`, the hands' start (`hand_x`, ±`hand_y`) and
    `_point_reward` / `_point_score`. EL 250, reset when either ``fd ≥ 1.5``.

    Deviations (all door tasks, besides the module's):
    - geometry (`sim.articulated`): leaves 0.395 × 0.6 × 0.016 m hinged at y = ±0.4, handle bars
      (capsules) at the fork's handle points, leaf hinge + (±0.04 out, ∓0.39 along the leaf); the
      frame stands at z 0.6, the handles' height (the fork's door is at z 0.7 with the mesh's
      handle 0.5 m along its link's axis), so that turning it π about y for the Inward tasks keeps
      the handles where the hands are (z 0.6);
    - which handle belongs to which hand follows the side: hand 0 at y = +0.2 (+0.5) takes the +y
      leaf's handle;
    - leaf hinges: damping 0.5 N·m·s/rad, frictionloss 0.2 N·m, armature 0.01 and a harder limit
      (the fork's leaves have drive mode NONE, so its stiffness 5 and damping 1 do not act; its
      shape friction 0.1 is kept out: MuJoCo takes the larger of a pair's values, the hands' 1);
    - base reach 0.5 m per axis (the table tasks' 0.3 m): a pushed leaf's handle travels ~0.4 m.
    """

    reset_fd = rewards.DOOR_RESET_FD
    base_reach = 0.5
    inward: ClassVar[bool] = False
    point_names = ("door:point0", "door:point1")
    joint_names = ("door:hinge0", "door:hinge1")
    hand_x: ClassVar[float] = 0.55
    hand_y: ClassVar[float] = 0.2

    @classmethod
    def default_config(cls) -> TaskConfig:
        x, y = cls.hand_x, cls.hand_y
        return TaskConfig(
            hands=(
                free_hand("R/", (x, y, 0.6), (np.pi, 1.57, 1.57), pos_range=cls.base_reach),
                free_hand("L/", (x, -y, 0.6), (np.pi, -1.57, 1.57), pos_range=cls.base_reach),
            ),
            objects=(),
            episode_length=250,
        )

    def build_spec(self) -> mujoco.MjSpec:
        scene = super().build_spec()
        add_door(scene, "door", DOOR_POS, self.inward)
        return scene

    def _point_score(self, pts: F64) -> F64:
        return rewards.door_open_success(pts[:, 0, 1], pts[:, 1, 1]).astype(np.float64)


class DoorOpenOutward(DoorTask):
    """Push both leaves of the closed door open, away from the hands (fork ``shadow_hand_door_open_outward``; seen).

    - Door (`sim.articulated.add_door`) frame at (0, 0, 0.6), identity orientation: two 0.395 × 0.6 m
      leaves hinged at y = ±0.4, each turning 0..π/2 towards −x, closed at reset. Handle points
      (leaf hinge + (0.04, ∓0.39, 0)) on the +x face. Hands at (0.55, ±0.2, 0.6), euler (π, ±1.57,
      1.57): fingers along −x towards the door, palms facing each other; free bases.
    - Actions 52. Observations 417: hands 2 × 199, the door frame's pose/vel 13 (constant), handle
      point 0 3, handle point 1 3.
    - Reward (fork) ``2 − fd_R − fd_L + [fd_R < 0.5 ∧ fd_L < 0.5]·2·|yR − yL|`` with ``fd_X`` hand X's
      fingertip distance to its leaf's handle point and ``yX`` that point's y. Success (latched)
      ``|yR − yL| > 0.5`` (each leaf open past ~70°). Reset when either ``fd ≥ 1.5`` or after 250 steps.
    """

    name = "DoorOpenOutward"
    base_pose = (*DOOR_POS, *OUTWARD)

    def _point_reward(self, fd: F64, pts: F64) -> F64:
        return rewards.door_open_reward(fd[:, 0], fd[:, 1], pts[:, 0, 1], pts[:, 1, 1])


class DoorOpenInward(DoorTask):
    """Pull both leaves of the closed door open, towards the hands (fork ``shadow_hand_door_open_inward``; seen).

    - DoorOpenOutward's door turned π about y (Bi-DexHands' euler (0, π, 0)): the leaves open towards
      +x, the hands' side, and the handles stand out on that side. Hands, observations (417), actions
      (52), success and resets as DoorOpenOutward.
    - Reward (fork) ``2 − fd_R − fd_L + [fd_R < 0.5 ∧ fd_L < 0.5]·5·|yR − yL|`` (the fork's ×5;
      upstream ×2).
    """

    name = "DoorOpenInward"
    inward = True
    base_pose = (*DOOR_POS, *INWARD)

    def _point_reward(self, fd: F64, pts: F64) -> F64:
        return rewards.door_open_reward(fd[:, 0], fd[:, 1], pts[:, 0, 1], pts[:, 1, 1], scale=5.0)


class DoorCloseInward(DoorTask):
    """Push both open leaves shut (fork ``shadow_hand_door_close_inward``; seen).

    - DoorOpenInward's door with both leaves open at π/2 at reset (towards +x); hands at
      (0.9, ±0.5, 0.6), euler (π, ±1.57, 1.57), outside the open leaves.
    - Actions 52. Observations 417 (as DoorOpenOutward).
    - Reward ``2 − fd_R − fd_L + [fd_R < 0.5 ∧ fd_L < 0.5]·(1 − 2·|yR − yL|)``. Success (latched)
      ``|yR − yL| < 0.5``. Reset when either ``fd ≥ 1.5`` or after 250 steps.
    """

    name = "DoorCloseInward"
    inward = True
    base_pose = (*DOOR_POS, *INWARD)
    hand_x = 0.9
    hand_y = 0.5
    start_angles = (0.5 * np.pi, 0.5 * np.pi)

    def _point_reward(self, fd: F64, pts: F64) -> F64:
        return rewards.door_close_reward(fd[:, 0], fd[:, 1], pts[:, 0, 1], pts[:, 1, 1])

    def _point_score(self, pts: F64) -> F64:
        return rewards.door_close_success(pts[:, 0, 1], pts[:, 1, 1]).astype(np.float64)


DOOR_CLOSE_OUTWARD_HAND_X = 0.05
"""DoorCloseOutward's hands start at x 0.05 (the fork's 0.9): DoorCloseInward's start mirrored
across the door plane, so that the fingertips are again just past the open leaves' free edges."""


class DoorCloseOutward(DoorTask):
    """Push both open leaves of the outward door shut (upstream ``shadow_hand_door_close_outward``; optional).

    - DoorOpenOutward's door (identity orientation) with both leaves open at π/2 at reset, towards
      −x (away from the side the hands work from in DoorOpenOutward); the handle bars then face the
      door's centre line. Hands at (0.05, ±0.5, 0.6), euler (π, ±1.57, 1.57): fingers along −x,
      palms facing each other, each hand outside its open leaf, the fingertips just past the leaf's
      free edge (x ≈ −0.43). Free bases, reach 0.5 m / 0.5 rad.
    - Actions 52. Observations 417 (as DoorOpenOutward).
    - Reward (upstream) ``6 − fd_R − fd_L + [fd_R < 0.5 ∧ fd_L < 0.5]·(1 − 2·|yR − yL|)``. Success
      (latched) ``|yR − yL| < 0.5`` (each leaf below ~1.28 rad). Reset when either ``fd ≥ 3`` or
      after 250 steps.

    Not in Ding et al.'s lists (the fork's scripts call it "not solved"); the fork's file equals
    upstream's. Deviations (besides `DoorTask`'s): the hands start at x 0.05, not the fork's 0.9.
    With our door the leaves open away from x 0.9 (to x −0.39 at π/2) and the fingertips would start
    ~0.83 m from their handles, ``fd`` ≈ 4.1 ≥ 3, so every episode would reset on its first step;
    at x 0.05 (`DOOR_CLOSE_OUTWARD_HAND_X`: DoorCloseInward's start mirrored across the door plane)
    ``fd`` is ≈ 0.5 per hand at reset, the handle bar being on the leaf's far side from the hand,
    and the hands close the leaves by pushing their outer faces. Since the open leaves' handles
    face each other, a hand outside its leaf cannot hook the bar; the fork's 6 and fd ≥ 3 are kept.
    """

    name = "DoorCloseOutward"
    reset_fd = rewards.DOOR_CLOSE_OUTWARD_RESET_FD
    base_pose = (*DOOR_POS, *OUTWARD)
    hand_x = DOOR_CLOSE_OUTWARD_HAND_X
    hand_y = 0.5
    start_angles = (0.5 * np.pi, 0.5 * np.pi)

    def _point_reward(self, fd: F64, pts: F64) -> F64:
        return rewards.door_close_reward(
            fd[:, 0], fd[:, 1], pts[:, 0, 1], pts[:, 1, 1], constant=rewards.DOOR_CLOSE_OUTWARD_CONSTANT
        )

    def _point_score(self, pts: F64) -> F64:
        return rewards.door_close_success(pts[:, 0, 1], pts[:, 1, 1]).astype(np.float64)
