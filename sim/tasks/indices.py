"""The index tables of a compiled task scene: where each hand's joints, actuators and sensors and each
object's and goal's joints sit in ``qpos``, ``qvel``, ``ctrl`` and ``sensordata``.

`IndexTables.from_model` builds them once when a task binds its model (`sim.tasks.base.Task.bind`);
the batched hooks and the observation plan (`sim.tasks.observations`) only gather with them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim.hands import FINGER_ACTUATORS, HAND_JOINTS

if TYPE_CHECKING:
    from sim.tasks.base import TaskConfig

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)  # eq=False: numpy fields have no single-bool ==
class IndexTables:
    """Index arrays of one model; per-hand tuples are in hand order (hand 0 is ``R/``)."""

    hand_qadr: I64
    """``[n_hands, 24]`` qpos addresses of the hand joints (`HAND_JOINTS` order)."""
    hand_dadr: I64
    """``[n_hands, 24]`` dof (qvel) addresses of the same joints."""
    hand_lo: F64
    hand_hi: F64
    """``[n_hands, 24]`` joint limits."""
    finger_act: I64
    """``[n_hands, 20]`` finger actuator ids (`FINGER_ACTUATORS` order)."""
    finger_lo: F64
    finger_hi: F64
    """``[n_hands, 20]`` finger actuator control ranges."""
    base_act: tuple[I64 | None, ...]
    base_scale: tuple[F64 | None, ...]
    base_qadr: tuple[I64 | None, ...]
    """Per hand, for a free base: actuator ids, action scale (m, rad) and qpos addresses of the 6 base
    joints (x, y, z, rx, ry, rz); None for a fixed base."""
    s_tips: tuple[I64, ...]
    """Sensor columns of the 5 fingertips × (pos, quat xyzw, linvel, angvel)."""
    s_tip_pos: I64
    s_tip_quat: I64
    """``[n_hands, 5, 3]`` / ``[n_hands, 5, 4]`` sensor columns of the fingertip (distal body) positions
    and wxyz orientations."""
    s_ft: tuple[I64, ...]
    """Sensor columns of the 5 fingertip force/torque pairs."""
    s_jfrc: tuple[I64, ...]
    """Sensor columns of the 24 joint actuator forces."""
    s_mount_pos: tuple[I64, ...]
    s_mount_quat: tuple[I64, ...]
    s_palm: tuple[I64, ...]
    """Sensor columns of the hand root position / wxyz orientation and the palm point."""
    s_palm_all: I64
    """``[n_hands, 3]`` palm point columns, stacked."""
    jfrc_cols: I64
    """All hands' joint force columns, hands in order."""
    hand_dof_cols: I64
    """All hands' joint dof addresses, the same order as `jfrc_cols`."""
    obj_qadr: I64
    obj_vadr: I64
    goal_qadr: I64
    """``[n_objects]`` qpos / qvel addresses of the object free joints and qpos of the goal markers."""
    obj_pos_cols: I64
    obj_quat_cols: I64
    """``[n_objects, 3]`` / ``[n_objects, 4]`` qpos columns of object positions and wxyz quaternions."""
    obj_pos0: F64
    goal_pos0: F64
    marker_pos0: F64
    """``[n_objects, 3]`` configured object start, target and drawn goal marker positions."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel, config: TaskConfig) -> IndexTables:
        """Look up every joint, actuator and sensor of `config`'s hands and objects in `model`."""
        prefixes = [h.prefix for h in config.hands]
        n_objects = len(config.objects)

        def jid(name: str) -> int:
            return int(model.joint(name).id)

        joints = [[jid(f"{p}robot0:{j}") for j in HAND_JOINTS] for p in prefixes]
        hand_qadr = np.array([[model.jnt_qposadr[j] for j in js] for js in joints])
        hand_dadr = np.array([[model.jnt_dofadr[j] for j in js] for js in joints])
        hand_lo = np.array([[model.jnt_range[j, 0] for j in js] for js in joints])
        hand_hi = np.array([[model.jnt_range[j, 1] for j in js] for js in joints])
        finger_act = np.array(
            [[model.actuator(f"{p}robot0:{a}").id for a in FINGER_ACTUATORS] for p in prefixes]
        )
        finger_lo = model.actuator_ctrlrange[finger_act, 0]
        finger_hi = model.actuator_ctrlrange[finger_act, 1]
        base_act: list[I64 | None] = []
        base_scale: list[F64 | None] = []
        base_qadr: list[I64 | None] = []
        for h in config.hands:
            if h.free_base:
                names = ("x", "y", "z", "rx", "ry", "rz")
                base_act.append(np.array([model.actuator(f"{h.prefix}A_base_{n}").id for n in names]))
                base_qadr.append(np.array([model.jnt_qposadr[jid(f"{h.prefix}base_{n}")] for n in names]))
                r, a = h.base_pos_range, h.base_rot_range
                base_scale.append(np.array([r, r, r, a, a, a]))
            else:
                base_act.append(None)
                base_qadr.append(None)
                base_scale.append(None)

        def sens(name: str) -> I64:
            s = model.sensor(name)
            return np.arange(model.sensor_adr[s.id], model.sensor_adr[s.id] + model.sensor_dim[s.id])

        xyzw = np.array([1, 2, 3, 0])
        s_tips, s_ft, s_jfrc = [], [], []
        s_tip_pos = [[sens(f"{p}tip{k}_pos") for k in range(5)] for p in prefixes]
        s_tip_quat = [[sens(f"{p}tip{k}_quat") for k in range(5)] for p in prefixes]
        s_mount_pos, s_mount_quat, s_palm = [], [], []
        for p in prefixes:
            tips, ft = [], []
            for k in range(5):
                tips += [sens(f"{p}tip{k}_pos"), sens(f"{p}tip{k}_quat")[xyzw]]
                tips += [sens(f"{p}tip{k}_linvel"), sens(f"{p}tip{k}_angvel")]
                ft += [sens(f"{p}tip{k}_force"), sens(f"{p}tip{k}_torque")]
            s_tips.append(np.concatenate(tips))
            s_ft.append(np.concatenate(ft))
            s_jfrc.append(np.concatenate([sens(f"{p}jfrc_{j}") for j in HAND_JOINTS]))
            s_mount_pos.append(sens(f"{p}mount_pos"))
            s_mount_quat.append(sens(f"{p}mount_quat"))
            s_palm.append(sens(f"{p}palm_pos"))
        # int64 and [n, 3] even without free objects (the articulated tasks have none)
        obj_qadr = np.array(
            [model.jnt_qposadr[jid(f"object{k}:joint")] for k in range(n_objects)], dtype=np.int64
        )
        obj_vadr = np.array(
            [model.jnt_dofadr[jid(f"object{k}:joint")] for k in range(n_objects)], dtype=np.int64
        )
        goal_qadr = np.array(
            [model.jnt_qposadr[jid(f"goal{k}:joint")] for k in range(n_objects)], dtype=np.int64
        )
        goal_pos0 = np.array([obj.goal_pos for obj in config.objects], dtype=np.float64).reshape(-1, 3)
        return cls(
            hand_qadr=hand_qadr,
            hand_dadr=hand_dadr,
            hand_lo=hand_lo,
            hand_hi=hand_hi,
            finger_act=finger_act,
            finger_lo=finger_lo,
            finger_hi=finger_hi,
            base_act=tuple(base_act),
            base_scale=tuple(base_scale),
            base_qadr=tuple(base_qadr),
            s_tips=tuple(s_tips),
            s_tip_pos=np.array(s_tip_pos),
            s_tip_quat=np.array(s_tip_quat),
            s_ft=tuple(s_ft),
            s_jfrc=tuple(s_jfrc),
            s_mount_pos=tuple(s_mount_pos),
            s_mount_quat=tuple(s_mount_quat),
            s_palm=tuple(s_palm),
            s_palm_all=np.stack(s_palm),  # [n_hands, 3]
            jfrc_cols=np.concatenate(s_jfrc),
            hand_dof_cols=hand_dadr.ravel(),
            obj_qadr=obj_qadr,
            obj_vadr=obj_vadr,
            goal_qadr=goal_qadr,
            obj_pos_cols=obj_qadr[:, None] + np.arange(3),
            obj_quat_cols=obj_qadr[:, None] + np.arange(3, 7),
            obj_pos0=np.array([obj.pos for obj in config.objects], dtype=np.float64).reshape(-1, 3),
            goal_pos0=goal_pos0,
            marker_pos0=goal_pos0 + np.array([obj.marker_offset for obj in config.objects]).reshape(-1, 3),
        )
