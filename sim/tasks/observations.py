"""The observation planner: Bi-DexHands' ``compute_full_state`` layout as a gather plan, and its evaluation.

The observation is planned once when a task binds its model: a list of `Segment` over a per-step
source row ``[qpos | qvel | sensordata | actions | goal_pos | goal_quat]``. Linear segments become
one gather-scale-offset; the few nonlinear ones (root Euler angles, world angular velocity,
quaternion difference) are computed batched afterwards (`ObsPlan.observe`).

Per hand (`hand_segments`): 24 joint positions scaled to [-1, 1], 0.2·joint velocities, 10·joint
actuator forces, 5 fingertips × (pos 3, quat xyzw 4, linvel 3, angvel 3), 10·fingertip force/torque
(5 × 6), then for a free base the hand root position and Euler angles, then the hand's last actions.
Per object (`object_segments`): pose 7, linvel 3, 0.2·angvel 3, goal pose 7 and ``q_obj ⊗ q_goal*`` 4
(quaternions xyzw). Tasks with their own object block (the table tasks, GraspAndPlace, LiftUnderarm)
assemble it from `object_state_segments`, `free_joint_state_segments`, `object_pose_segment`, `object_pos_segment`,
`object_point_segment`, `goal_pos_segment`, `constant_segment` and `zero_segment`. Observations are
clipped to ±5.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim import rotations as R
from sim.tasks.indices import IndexTables

if TYPE_CHECKING:
    from sim.tasks.base import BatchState

F64 = NDArray[np.float64]
Nonlinear = dict[str, tuple[NDArray[np.int64], ...]]

OBS_CLIP = 5.0
DOF_VEL_SCALE = 0.2
DOF_FORCE_SCALE = 10.0
FT_FORCE_SCALE = 10.0
OBJ_ANGVEL_SCALE = 0.2


@dataclass(frozen=True)
class Segment:
    """A run of observation columns: ``src`` columns of the source row, then scale and offset.

    ``kind`` is ``lin``, ``jpos`` (linear, then clipped to [-1, 1]) or a nonlinear term: ``euler``
    (of the wxyz quaternion at ``src``), ``angvel`` (``aux`` local angular velocity rotated by the
    quaternion at ``src``), ``qdiff`` (``q_src ⊗ q_aux*``, xyzw) or ``point`` (the world position of
    the body-frame point ``offset`` on the body at position ``src``, wxyz orientation ``aux``).
    """

    kind: str
    src: NDArray[np.int64]
    scale: F64 | float = 1.0
    offset: F64 | float = 0.0
    aux: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def segment_width(seg: Segment) -> int:
    """Observation columns `seg` fills."""
    return {"euler": 3, "angvel": 3, "qdiff": 4, "point": 3}.get(seg.kind, len(seg.src))


def source_offsets(model: mujoco.MjModel, act_dim: int, n_objects: int) -> dict[str, int]:
    """Where each block starts in the source row (keys ``qpos qvel sens act goal_pos goal_quat``)."""
    m = model
    sizes = {"qpos": m.nq, "qvel": m.nv, "sens": m.nsensordata, "act": act_dim,
             "goal_pos": 3 * n_objects, "goal_quat": 4 * n_objects}  # fmt: skip
    src, at = {}, 0
    for key, size in sizes.items():
        src[key] = at
        at += size
    return src


def hand_segments(
    index: IndexTables, src: dict[str, int], h: int, free_base: bool, act_offset: int, n_act: int
) -> list[Segment]:
    """Bi-DexHands' per-hand block of hand ``h``, in order (see the module docstring); its actions are
    the ``n_act`` action columns from ``act_offset``."""
    lo, hi = index.hand_lo[h], index.hand_hi[h]
    segs: list[Segment] = [
        Segment("jpos", index.hand_qadr[h] + src["qpos"], 2.0 / (hi - lo), -(hi + lo) / (hi - lo)),
        Segment("lin", index.hand_dadr[h] + src["qvel"], DOF_VEL_SCALE),
        Segment("lin", index.s_jfrc[h] + src["sens"], DOF_FORCE_SCALE),
        Segment("lin", index.s_tips[h] + src["sens"]),
        Segment("lin", index.s_ft[h] + src["sens"], FT_FORCE_SCALE),
    ]
    if free_base:
        segs.append(Segment("lin", index.s_mount_pos[h] + src["sens"]))
        segs.append(Segment("euler", index.s_mount_quat[h] + src["sens"]))
    off = act_offset
    segs.append(Segment("lin", np.arange(off, off + n_act) + src["act"]))
    return segs


def object_state_segments(index: IndexTables, src: dict[str, int], k: int) -> list[Segment]:
    """Object ``k``'s pose 7 (xyzw), linvel 3 and 0.2·angvel 3 (world): Bi-DexHands' 13-column block."""
    return free_joint_state_segments(src, int(index.obj_qadr[k]), int(index.obj_vadr[k]))


def free_joint_state_segments(src: dict[str, int], qadr: int, vadr: int) -> list[Segment]:
    """The 13-column pose (xyzw) / linvel / 0.2·angvel (world) block of the free joint whose qpos
    starts at ``qadr`` and qvel at ``vadr`` (an object's, or an articulated object's root)."""
    q, v = qadr + src["qpos"], vadr + src["qvel"]
    return [
        Segment("lin", q + np.array([0, 1, 2, 4, 5, 6, 3])),
        Segment("lin", v + np.arange(3)),
        Segment("angvel", q + np.arange(3, 7), aux=v + np.arange(3, 6)),
    ]


def object_pose_segment(index: IndexTables, src: dict[str, int], k: int) -> Segment:
    """Object ``k``'s position and xyzw orientation (7 columns)."""
    return Segment("lin", index.obj_qadr[k] + src["qpos"] + np.array([0, 1, 2, 4, 5, 6, 3]))


def object_point_segment(
    index: IndexTables, src: dict[str, int], k: int, offset: tuple[float, float, float]
) -> Segment:
    """World position of the point ``offset`` (object ``k``'s frame) on object ``k`` (3 columns):
    Bi-DexHands' handle points ``pos + quat_apply(rot, offset)``."""
    q = index.obj_qadr[k] + src["qpos"]
    return Segment(
        "point", q + np.arange(3), offset=np.array(offset, dtype=np.float64), aux=q + np.arange(3, 7)
    )


def object_pos_segment(index: IndexTables, src: dict[str, int], k: int) -> Segment:
    """Object ``k``'s position (3 columns)."""
    return Segment("lin", index.obj_qadr[k] + src["qpos"] + np.arange(3))


def goal_pos_segment(src: dict[str, int], k: int) -> Segment:
    """Object ``k``'s target position (3 columns)."""
    return Segment("lin", src["goal_pos"] + 3 * k + np.arange(3))


def constant_segment(values: NDArray[np.float64] | list[float]) -> Segment:
    """Columns that always hold ``values`` (the pose of a static object, GraspAndPlace's bucket)."""
    vals = np.asarray(values, dtype=np.float64)
    return Segment("lin", np.zeros(vals.size, dtype=np.int64), 0.0, vals)


def zero_segment(width: int) -> Segment:
    """``width`` columns that are always 0: Bi-DexHands' unused tail of ``obs_buf`` (PushBlock and
    BlockStack declare 428 observations and fill fewer)."""
    return constant_segment(np.zeros(width))


def object_segments(index: IndexTables, src: dict[str, int], k: int) -> list[Segment]:
    """Object pose 7 (xyzw), linvel 3, 0.2·angvel 3 (world), goal pose 7, ``q_obj ⊗ q_goal*`` 4."""
    gq = src["goal_quat"] + 4 * k + np.arange(4)
    wxyz = index.obj_qadr[k] + src["qpos"] + np.arange(3, 7)
    return object_state_segments(index, src, k) + [
        goal_pos_segment(src, k),
        Segment("lin", gq[[1, 2, 3, 0]]),
        Segment("qdiff", wxyz, aux=gq),
    ]


@dataclass(frozen=True, eq=False)  # eq=False: numpy fields have no single-bool ==
class ObsPlan:
    """Segments compiled into one gather-scale-offset over the source row plus the nonlinear terms."""

    lin_src: NDArray[np.int64]
    lin_scale: F64
    lin_offset: F64
    joint_cols: NDArray[np.int64]
    """``[n_hands, 24]`` observation columns of the scaled joint positions (clipped to [-1, 1])."""
    nonlinear: Nonlinear
    """Per nonlinear kind present: (observation columns, ``src`` columns, ``aux`` columns), stacked."""
    point_offsets: F64
    """``[n_points, 3]`` body-frame offsets of the ``point`` segments, in the order of ``nonlinear["point"]``."""

    @classmethod
    def build(cls, segments: list[Segment], obs_dim: int, name: str = "") -> ObsPlan:
        """Compile ``segments`` (in observation order); they must fill exactly ``obs_dim`` columns."""
        src, scale, offset = [], [], []
        jpos_cols: list[NDArray[np.int64]] = []
        nonlinear: dict[str, list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]]] = {
            "euler": [], "angvel": [], "qdiff": [], "point": []
        }  # fmt: skip
        point_offsets: list[F64] = []
        col = 0
        for seg in segments:
            width = segment_width(seg)
            cols = np.arange(col, col + width)
            if seg.kind in nonlinear:
                nonlinear[seg.kind].append((cols, seg.src, seg.aux))
                if seg.kind == "point":
                    point_offsets.append(np.broadcast_to(seg.offset, (3,)))
                src.append(np.zeros(width, dtype=np.int64))
                scale.append(np.zeros(width))
                offset.append(np.zeros(width))
            else:
                if seg.kind == "jpos":
                    jpos_cols.append(cols)
                src.append(seg.src)
                scale.append(np.broadcast_to(seg.scale, (width,)))
                offset.append(np.broadcast_to(seg.offset, (width,)))
            col += width
        if col != obs_dim:
            raise AssertionError(f"{name}: observation plan has {col} columns, expected {obs_dim}")
        return cls(
            lin_src=np.concatenate(src),
            lin_scale=np.concatenate(scale),
            lin_offset=np.concatenate(offset),
            joint_cols=np.stack(jpos_cols),  # [n_hands, 24]
            point_offsets=np.array(point_offsets, dtype=np.float64).reshape(-1, 3),
            nonlinear={
                kind: tuple(np.stack(parts) for parts in zip(*entries, strict=True))
                for kind, entries in nonlinear.items()
                if entries
            },
        )

    def observe(self, st: BatchState) -> NDArray[np.float32]:
        """Observations ``[N, obs_dim]`` float32, clipped to ±5."""
        n = st.qpos.shape[0]
        src = np.concatenate(
            [
                st.qpos,
                st.qvel,
                st.sensordata,
                st.actions,
                st.goal_pos.reshape(n, -1),
                st.goal_quat.reshape(n, -1),
            ],
            axis=1,
        )
        obs = src[:, self.lin_src]
        obs *= self.lin_scale
        obs += self.lin_offset
        jc = self.joint_cols
        obs[:, jc] = np.clip(obs[:, jc], -1.0, 1.0)
        if "euler" in self.nonlinear:
            cols, quat, _ = self.nonlinear["euler"]
            obs[:, cols] = R.euler_xyz(src[:, quat])
        if "angvel" in self.nonlinear:
            cols, quat, local = self.nonlinear["angvel"]  # free-joint angular velocity is body-local
            obs[:, cols] = OBJ_ANGVEL_SCALE * R.quat_rotate(src[:, quat], src[:, local])
        if "qdiff" in self.nonlinear:
            cols, quat, goal = self.nonlinear["qdiff"]
            obs[:, cols] = R.wxyz_to_xyzw(R.quat_mul(src[:, quat], R.quat_conj(src[:, goal])))
        if "point" in self.nonlinear:
            cols, pos, quat = self.nonlinear["point"]
            q = src[:, quat]  # [N, n_points, 4]
            obs[:, cols] = src[:, pos] + R.quat_rotate(
                q, np.broadcast_to(self.point_offsets, q.shape[:-1] + (3,))
            )
        np.clip(obs, -OBS_CLIP, OBS_CLIP, out=obs)
        return obs.astype(np.float32)
