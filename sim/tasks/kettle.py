"""Kettle (upstream ``shadow_hand_kettle.py``; optional, not among the paper's seen or unseen tasks,
`sim.registry.OPTIONAL_TASKS`): hand 0 takes a kettle on the table by its handle, hand 1 the bucket
beside it, and the kettle's spout is brought to the bucket's opening, with the kettle of
`sim.vessels.add_kettle` and the loose bucket of `sim.vessels.add_bucket`.

Kettle and bucket are loose (free root bodies), as in `sim.tasks.free_articulated`, whose observation
assembly and fingertip distances this task reuses: the first 13 object columns are the kettle's live
pose (xyzw), linear velocity and 0.2·angular velocity, then the kettle's handle point and the bucket
point (upstream's 417 columns). Hand 0 (``R/``, on +y) measures its ``fd`` to the handle point, hand 1
to the bucket point; the spout point (a third ``framepos`` sensor) enters only the reward.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim import rewards
from sim import rotations as R
from sim.tasks.base import F64, BatchState, StepResult, TaskConfig
from sim.tasks.catch import free_hand
from sim.tasks.free_articulated import FreeArticulatedTask
from sim.vessels import BUCKET_POINT_HEIGHT, KETTLE_BOTTOM, add_bucket, add_kettle

KETTLE_TABLE_HEIGHT = 0.4
KETTLE_TABLE = (0.5, 1.0, KETTLE_TABLE_HEIGHT)
"""The fork's table: 0.5 × 1.0 m, 0.4 m tall."""
KETTLE_POS = (0.0, 0.0, KETTLE_TABLE_HEIGHT - KETTLE_BOTTOM)
"""The kettle's frame at the fork's (0, 0, 0.5), its bottom on the table top."""
_w, _x, _y, _z = (float(v) for v in R.quat_from_euler_zyx(0.0, 0.0, 1.57))
KETTLE_QUAT = (_w, _x, _y, _z)
"""The kettle's start orientation, the fork's euler (0, 0, 1.57): handle (local +x) on world +y, spout
on −y."""
KETTLE_BUCKET_POS = (0.0, -0.3, KETTLE_TABLE_HEIGHT + BUCKET_POINT_HEIGHT)
"""The bucket's frame: at the fork's (0, −0.3), standing on the table (its bottom 0.05 m lower)."""
KETTLE_BASE_REACH = 0.5
"""Each hand's base reach per axis (m): the fingertips start ~0.3 m in front of (+x) their points."""


class Kettle(FreeArticulatedTask):
    """Bring the kettle's spout to the bucket's opening (upstream ``shadow_hand_kettle``; optional).

    - Table 0.5 × 1.0 × 0.4 m. Hands at (0.55, ±0.2, 0.6), euler (π, ±1.57, 1.57): fingers along −x,
      palms facing each other; free bases, reach 0.5 m / 0.5 rad, the fork's transition scale 0.5
      (≤ 833 N) and orientation scale 0.1 (≤ 1.67 N·m). The kettle (`sim.vessels.add_kettle`:
      cylinder r 0.07 m, 0.14 m tall, handle bar 0.15 m out, a bent spout to its tip 0.2 m out and
      0.07 m up; 1.15 kg) stands loose at (0, 0, 0.5), euler (0, 0, 1.57): handle point (0, 0.15, 0.5) on hand 0's
      side, spout tip (0, −0.2, 0.57). The bucket (`sim.vessels.add_bucket`, loose: 0.13 m square,
      0.10 m tall, 0.32 kg) stands at (0, −0.3) on the table, its point (the opening's centre) at
      (0, −0.3, 0.5), 0.12 m from the spout at reset.
    - Actions 52. Observations 417: hands 2 × 199, the kettle's pose/linvel/0.2·angvel 13, handle
      point 3, bucket point 3.
    - Reward ``1 + [fd_R < 0.7 ∧ fd_L < 0.7]·(0.5 − 2·‖bucket − spout‖) − fd_R − fd_L`` with ``fd_R``
      hand 0's fingertip distance to the handle point and ``fd_L`` hand 1's to the bucket point.
      Success (latched) ``‖bucket − spout‖ < 0.05``. Reset when the bucket point is at z ≤ 0.2 (the
      bucket off the table) or after 125 steps; no reset on ``fd``, as upstream.

    Deviations (besides those of `sim.tasks.free_articulated`): kettle and bucket are ours
    (primitives, not the PartNet-Mobility meshes); the handle and spout points keep the fork's offsets
    in our kettle's frame (placed 0.1 m above its bottom so that the fork's start z 0.5 stands it on
    the table). The fork's bucket point is its link − 0.1 m along z, in the mesh's frame; with our
    bucket that would lie under the table, so the point is the centre of the bucket's opening at the
    rim (pouring is the spout within 0.05 m of it), and the bucket stands on the table with its frame
    0.05 m above its bottom (the fork's z 0.5 belongs to the mesh). The fork's 20 small balls (water,
    radius 0.005 m, in a pyramid at z 0.54 beside the kettle, read by no reward) and its goal object
    (parked 10 m up, with no observation columns) are not built; the mesh's lid slide is left out.
    The spout is bent (`sim.vessels.KETTLE_SPOUT_BEND`: steeply up from the wall, then nearly level to
    the tip), so that a bucket held with its opening 0.03 m under the tip clears it; with a straight
    spout from the wall to the tip the rim meets the spout before the opening comes within 0.05 m of
    the tip. The bucket is loose, as upstream (its asset options never set ``fix_base_link``), density
    500, so hand 1 can carry it to the spout.
    """

    name = "Kettle"
    episode_steps = 125
    base_reach = KETTLE_BASE_REACH
    object_name = "kettle"
    object_pos = KETTLE_POS
    object_quat = KETTLE_QUAT
    point_names = ("kettle:handle_point", "bucket:point")
    # set by `bind`
    s_spout: np.ndarray
    """The spout point's three sensor columns."""

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                free_hand("R/", (0.55, 0.2, 0.6), (np.pi, 1.57, 1.57), 0.5, 0.1, pos_range=cls.base_reach),
                free_hand("L/", (0.55, -0.2, 0.6), (np.pi, -1.57, 1.57), 0.5, 0.1, pos_range=cls.base_reach),
            ),
            objects=(),
            episode_length=cls.episode_steps,
            table=KETTLE_TABLE,
        )

    def add_object_to(self, scene: mujoco.MjSpec) -> None:
        add_kettle(scene, self.object_name, self.object_pos, self.object_quat)
        add_bucket(scene, KETTLE_BUCKET_POS, free=True)

    def bind(self, model: mujoco.MjModel) -> None:
        self.s_spout = model.sensor_adr[model.sensor("kettle:spout_point").id] + np.arange(3)
        super().bind(model)

    def spout_point(self, sensordata: F64) -> F64:
        """The spout's tip, ``[N, 3]``."""
        return sensordata[:, self.s_spout]

    def spout_distance(self, sensordata: F64) -> F64:
        """``‖bucket − spout‖``, ``[N]`` (m)."""
        return np.linalg.norm(self.points(sensordata)[:, 1] - self.spout_point(sensordata), axis=-1)

    def evaluate(self, st: BatchState) -> StepResult:
        pts = self.points(st.sensordata)
        fd = self.finger_distances(st, pts)
        d_spout = self.spout_distance(st.sensordata)
        success = rewards.kettle_success(d_spout)
        return StepResult(
            reward=rewards.kettle_reward(fd[:, 0], fd[:, 1], d_spout),
            success=success,
            terminated=rewards.kettle_reset(pts[:, 1, 2]),
            goal_reached=np.zeros(st.qpos.shape[0], dtype=bool),
            score=success.astype(np.float64),
        )
