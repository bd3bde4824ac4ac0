"""GraspAndPlace and the unseen GraspAndPlaceEgg: pick up the object and put it in the bucket (the fork's
``shadow_hand_grasp_and_place.py`` and ``shadow_hand_grasp_and_place_egg.py``).

Two palm-down free-base hands over a 1 × 1 × 0.6 m table; the object (the 0.05 m cube, or the egg)
on hand 1's (``L/``) side at y = −0.2, the static bucket of `sim.vessels` on hand 0's (``R/``) side at
y = +0.2. Hand 0's fingertip distance ``fd_R`` is measured to the bucket point, hand 1's ``fd_L`` to
the object, as in the fork (its "right handle" is the bucket link, its "left handle" the block).

Common deviations (both tasks), besides the table tasks' (`sim.tasks.table`: friction 1, the object
starting at rest on the table, the hand root position being the mount's):
- the bucket is static (TASKS.md; the fork's bucket is a free mesh body of density 2000) and built
  from five boxes, 0.13 m square and 0.10 m tall (`sim.vessels`). So the fork's upright term
  ``bucket_up`` is always 1 and its reset on a tipped bucket (``bucket_up ≤ 0.8``) cannot happen;
- the bucket point is the bucket's frame, 0.05 m above its bottom as the fork's mesh link origin
  (~0.053 m above the mesh's bottom). So, as in the fork, the reward's axis term ``rot`` is +5 with
  the object held above that point and −5 with it lying on the bucket's floor (0.015 m below it);
  success (``d < 0.2``) holds in both. (The inner floor would have been the natural point, but it
  puts hand 0's fingertips 1.13 m from it at the start, past the 1.1 m reset.)
- the position-actuated base (`sim.tasks.catch`) with the fork's ``transition_scale 0.5`` (≤ 833 N)
  and ``orientation_scale 0.1`` (≤ 1.67 N·m) and a reach of 0.5 m per axis (the table tasks':
  0.3 m), because hand 1 must carry the object 0.4 m across to the bucket and lift it over the rim;
- observations are TASKS.md's 425 (hands 2 × 199, then the object's pose/linvel/0.2·angvel 13, the
  object's pose 7 and the bucket's pose 7, quaternions xyzw). The fork's code fills the 13 with the
  bucket actor's root state and writes the bucket link before the block; with a static bucket those
  13 would be constants, so TASKS.md's order, which gives the object's velocities, is used.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from sim import rewards
from sim import rotations as R
from sim.tasks.base import BOOL, F64, BatchState, ObjectSlot, TaskConfig
from sim.tasks.catch import free_hand
from sim.tasks.observations import Segment, constant_segment, object_pose_segment, object_state_segments
from sim.tasks.table import CUBE_REST_Z, TABLE_HEIGHT, TableTask
from sim.vessels import BUCKET_POINT_HEIGHT, BUCKET_WALL, add_bucket

BUCKET_POINT = (0.0, 0.2, TABLE_HEIGHT + BUCKET_POINT_HEIGHT)
"""The bucket point (its frame, 0.05 m above its bottom), the object's goal; the bucket stands on
the table at (0, 0.2)."""
BUCKET_UP = np.array([0.0, 0.0, 1.0])
"""The static bucket's up axis in the world."""
BUCKET_FLOOR = TABLE_HEIGHT + BUCKET_WALL
"""Height of the bucket's inner floor (the goal marker rests on it)."""
EGG_REST_Z = TABLE_HEIGHT + 0.03
"""Height of the egg's centre lying on its side (semi-axes 0.03, 0.03, 0.04) on the table."""
EGG_QUAT = tuple(float(x) for x in R.quat_from_euler_zyx(0.5 * np.pi, 0.5 * np.pi, 0.0))
"""The fork's block start euler (1.57, 1.57, 0), kept for the egg: its long axis along y, on its side."""


class GraspAndPlace(TableTask):
    """Pick up the cube with hand 1 and drop it into the bucket under hand 0 (fork ``shadow_hand_grasp_and_place``).

    - Table 1 × 1 × 0.6 m. Hands at (0.55, ±0.2, 0.8), euler (π, 0, 1.57): palms down, fingers along
      −x; free bases. Cube at (0, −0.2, 0.625); bucket standing at (0, 0.2, 0.6), its point at
      (0, 0.2, 0.65), the object's goal.
    - Actions 52. Observations 425 (module docstring).
    - Reward (fork) ``r_R + r_L + rot + up + bucket_up + grasp`` (`sim.rewards.grasp_and_place_reward`),
      with ``fd_R`` to the bucket point and ``fd_L`` to the cube.
    - Success (latched) ``‖bucket − block‖ < 0.2``. Reset when either ``fd ≥ 1.1``, the cube is 0.5 m
      or more from the bucket point, or after 300 steps (the fork's EL; upstream 500).

    Deviations: the module's. The fork's object starts at z 0.6, half inside the table, with euler
    (1.57, 1.57, 0), a symmetry of the cube; here it rests on the table, square (z 0.625).
    """

    name = "GraspAndPlace"
    object_obs_dim = 27
    reset_fd = rewards.GRASP_AND_PLACE_RESET_FD
    base_reach: ClassVar[float] = 0.5
    kind: ClassVar[str] = "cube"
    rest_z: ClassVar[float] = CUBE_REST_Z
    start_quat: ClassVar[tuple[float, ...]] = (1.0, 0.0, 0.0, 0.0)

    @classmethod
    def default_config(cls) -> TaskConfig:
        euler = (np.pi, 0.0, 1.57)
        quat = (cls.start_quat[0], cls.start_quat[1], cls.start_quat[2], cls.start_quat[3])
        return TaskConfig(
            hands=(
                free_hand("R/", (0.55, 0.2, 0.8), euler, 0.5, 0.1, pos_range=cls.base_reach),
                free_hand("L/", (0.55, -0.2, 0.8), euler, 0.5, 0.1, pos_range=cls.base_reach),
            ),
            objects=(
                ObjectSlot(
                    cls.kind,
                    (0.0, -0.2, cls.rest_z),
                    BUCKET_POINT,
                    rotation="none",
                    marker_offset=(0.0, 0.0, BUCKET_FLOOR + cls.rest_z - TABLE_HEIGHT - BUCKET_POINT[2]),
                    quat=quat,
                ),  # fmt: skip
            ),
            episode_length=300,
            table=(1.0, 1.0, TABLE_HEIGHT),
        )

    def build_spec(self) -> mujoco.MjSpec:
        scene = super().build_spec()
        add_bucket(scene, BUCKET_POINT)
        return scene

    def _bucket(self, n: int) -> F64:
        return np.broadcast_to(np.asarray(BUCKET_POINT), (n, 3))

    def fd_targets(self, obj_pos: F64) -> F64:
        """Hand 0 to the bucket point, hand 1 to the object."""
        return np.stack([self._bucket(obj_pos.shape[0]), obj_pos[:, 0]], axis=1)

    def _object_obs(self) -> list[Segment]:
        ix, src = self.index, self._src
        bucket_pose = [*BUCKET_POINT, 0.0, 0.0, 0.0, 1.0]  # xyzw identity
        return object_state_segments(ix, src, 0) + [
            object_pose_segment(ix, src, 0),
            constant_segment(bucket_pose),
        ]

    def _reward(self, fd: F64, d: F64, obj_pos: F64) -> F64:
        n = obj_pos.shape[0]
        up = np.broadcast_to(BUCKET_UP, (n, 3))
        return rewards.grasp_and_place_reward(fd[:, 0], fd[:, 1], self._bucket(n), obj_pos[:, 0], up)

    def _score(self, d: F64, obj_pos: F64) -> F64:
        return rewards.grasp_and_place_success(d[:, 0]).astype(np.float64)

    def _get_terminated(self, obj_pos: F64, st: BatchState, fd: F64 | None = None) -> BOOL:
        far = np.linalg.norm(obj_pos[:, 0] - self._bucket(obj_pos.shape[0]), axis=-1)
        return super()._get_terminated(obj_pos, st, fd) | (far >= rewards.GRASP_AND_PLACE_RESET_DIST)


class GraspAndPlaceEgg(GraspAndPlace):
    """Unseen (fork ``shadow_hand_grasp_and_place_egg``): GraspAndPlace with the egg instead of the cube.

    - The egg (ellipsoid 0.03 × 0.03 × 0.04 m, density 500) lies on its side at (0, −0.2, 0.63), long
      axis along y (the fork's start euler (1.57, 1.57, 0)); everything else as GraspAndPlace.
    - Reward and success as GraspAndPlace (``grasp`` still measures from the fork's 0.625, so the egg
      at rest scores 0.25). Reset when either ``fd ≥ 1.3``, the egg is 0.5 m or more from the bucket
      point, or after 300 steps. Observations 425, actions 52.

    Deviations: GraspAndPlace's; the egg starts resting on the table (the fork spawns it at z 0.6,
    half inside the table). Physics tuning: the convex collision tolerance is 1e-8 (MuJoCo's default
    1e-6): at 1e-6 the ellipsoid-box contact point on the table is off by enough to roll the resting
    egg ever faster (0.13 m in 300 steps at zero action); at 1e-8 it stays within 1 µm, at no
    measurable cost.
    """

    name = "GraspAndPlaceEgg"
    reset_fd = rewards.GRASP_AND_PLACE_EGG_RESET_FD
    kind = "egg"
    rest_z = EGG_REST_Z
    start_quat = EGG_QUAT
    ccd_tolerance: ClassVar[float] = 1e-8

    def build_spec(self) -> mujoco.MjSpec:
        scene = super().build_spec()
        scene.option.ccd_tolerance = self.ccd_tolerance
        return scene
