"""The task contract: a scene description, and batched pure functions for reset, observation and reward.

A task is a `TaskConfig` (hands, objects, episode length, reset noise) plus three private hooks in
the style of MuJoCo Playground: `Task._get_reward`, `Task._get_success` and `Task._get_terminated`.
Everything works on batch arrays (``[N, ...]``, one row per environment) built from ``qpos``,
``qvel`` and ``sensordata`` only, so a GPU backend (MJX / MuJoCo Warp) can sit behind the same code.

Observation blocks follow Bi-DexHands' ``compute_full_state`` (docs/sim.md, "Observations"), per hand:
24 joint positions scaled to [-1, 1], 0.2·joint velocities, 10·joint actuator forces, 5 fingertips ×
(pos 3, quat xyzw 4, linvel 3, angvel 3), 10·fingertip force/torque (5 × 6), then for a free base the
hand root position and Euler angles, then the hand's last actions (26, or 20 for a fixed base).
Each object adds pose 7, linvel 3, 0.2·angvel 3, goal pose 7 and ``q_obj ⊗ q_goal*`` 4 (quaternions
xyzw). Observations are clipped to ±5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim import rotations as R
from sim.hands import FINGER_ACTUATORS, HAND_JOINTS, SUBSTEPS, HandPlacement, add_hand, new_scene
from sim.objects import add_goal, add_object

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]

OBS_CLIP = 5.0
DOF_VEL_SCALE = 0.2
DOF_FORCE_SCALE = 10.0
FT_FORCE_SCALE = 10.0
OBJ_ANGVEL_SCALE = 0.2


@dataclass(frozen=True)
class ObjectSlot:
    """One manipulated object: its kind, start position, target position and rotation sampler.

    ``rotation`` is ``"random"`` (Bi-DexHands ``randomize_rotation``) or ``"pen"``
    (``randomize_rotation_pen``); it draws both the start and the goal orientation.
    ``marker_offset`` displaces only the drawn goal marker (ShadowHand shows it beside the hand).
    """

    kind: str
    pos: tuple[float, float, float]
    goal_pos: tuple[float, float, float]
    rotation: str = "random"
    marker_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class TaskConfig:
    """Everything that makes a task, in Bi-DexHands' units (metres, radians, control steps)."""

    hands: tuple[HandPlacement, ...]
    """Hand placements; hand 0 is ``R/`` and hand 1 ``L/``."""
    objects: tuple[ObjectSlot, ...]
    """Manipulated objects, each with a goal."""
    episode_length: int
    """``episodeLength``: the episode times out when ``progress ≥ episode_length - timeout_margin``."""
    timeout_margin: int = 0
    """0 for Bi-DexHands tasks; 1 for ShadowHand (IsaacGymEnvs resets at ``EL − 1``)."""
    dof_noise: float = 0.0
    """``resetDofPosRandomInterval``: hand joints reset to ``dof_noise · U(lo, hi)``."""
    pos_noise: float = 0.0
    """``resetPositionNoise``: objects start at ``pos + pos_noise · U(-1, 1)³``."""
    substeps: int = SUBSTEPS
    """Physics steps (dt 1/120 s) per control step (1/60 s)."""


@dataclass
class BatchState:
    """The batch arrays every task hook reads (one row per environment)."""

    qpos: F64
    qvel: F64
    sensordata: F64
    goal_pos: F64
    """``[N, n_objects, 3]`` target positions."""
    goal_quat: F64
    """``[N, n_objects, 4]`` target orientations (wxyz)."""
    palm0: F64
    """``[N, n_hands, 3]`` palm points at reset (reference for base-drift resets)."""
    actions: F64
    """``[N, act_dim]`` last applied (clipped) actions."""
    progress: NDArray[np.int64]
    success: BOOL


@dataclass
class StepResult:
    """What a task computes from a batch after a step."""

    reward: F64
    success: BOOL
    terminated: BOOL
    goal_reached: BOOL = field(default_factory=lambda: np.zeros(0, dtype=bool))


@dataclass(frozen=True)
class Segment:
    """A run of observation columns: ``src`` columns of the source row, then scale and offset.

    ``kind`` is ``lin``, ``jpos`` (linear, then clipped to [-1, 1]) or a nonlinear term: ``euler``
    (of the wxyz quaternion at ``src``), ``angvel`` (``aux`` local angular velocity rotated by the
    quaternion at ``src``) or ``qdiff`` (``q_src ⊗ q_aux*``, xyzw).
    """

    kind: str
    src: NDArray[np.int64]
    scale: F64 | float = 1.0
    offset: F64 | float = 0.0
    aux: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


@dataclass
class ResetSample:
    """A fresh episode start for one environment."""

    qpos: F64
    goal_pos: F64
    goal_quat: F64


def _rotation(kind: str, r0: float, r1: float) -> F64:
    """Bi-DexHands' start/goal orientation samplers from two numbers in [-1, 1] (scalar, fast path).

    ``random``: ``q(x, π·r0) ⊗ q(y, π·r1)``; ``pen``: ``q(x, π/2 + 0.3·r0) ⊗ q(z, π·r0)``.
    """
    if kind == "pen":
        a, b = 0.5 * (0.5 * math.pi + 0.3 * r0), 0.5 * math.pi * r0
        ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        return np.array([ca * cb, sa * cb, -sa * sb, ca * sb])  # q(x, 2a) ⊗ q(z, 2b)
    a, b = 0.5 * math.pi * r0, 0.5 * math.pi * r1
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    return np.array([ca * cb, sa * cb, ca * sb, sa * sb])  # q(x, 2a) ⊗ q(y, 2b)


class Task:
    """Base of every task. Subclasses set `name` and `default_config` and override the hooks."""

    name: ClassVar[str] = ""

    def __init__(self) -> None:
        self.config = self.default_config()
        self.n_hands = len(self.config.hands)
        self.n_objects = len(self.config.objects)
        self.episode_length = self.config.episode_length
        self._hand_act = [26 if h.free_base else 20 for h in self.config.hands]
        self._act_offset = np.concatenate([[0], np.cumsum(self._hand_act)]).astype(int)
        self.act_dim = int(self._act_offset[-1])
        self.obs_dim = self._obs_dim()
        self.model: mujoco.MjModel | None = None

    @classmethod
    def default_config(cls) -> TaskConfig:
        raise NotImplementedError

    # ------------------------------------------------------------------ scene
    def build_spec(self) -> mujoco.MjSpec:
        """The MjSpec of one environment's scene."""
        scene = new_scene()
        for hand in self.config.hands:
            add_hand(scene, hand)
        for k, obj in enumerate(self.config.objects):
            add_object(scene, f"object{k}", obj.kind, obj.pos)
            marker = tuple(np.add(obj.goal_pos, obj.marker_offset))
            add_goal(scene, f"goal{k}", obj.kind, marker)
        return scene

    def build_model(self) -> mujoco.MjModel:
        """Compile the scene and bind the index tables the batched hooks use."""
        model = self.build_spec().compile()
        self.bind(model)
        return model

    def bind(self, model: mujoco.MjModel) -> None:
        """Precompute qpos/qvel/sensor/actuator index arrays for `model`."""
        self.model = model
        prefixes = [h.prefix for h in self.config.hands]

        def jid(name: str) -> int:
            return int(model.joint(name).id)

        joints = [[jid(f"{p}robot0:{j}") for j in HAND_JOINTS] for p in prefixes]
        self.hand_qadr = np.array([[model.jnt_qposadr[j] for j in js] for js in joints])
        self.hand_dadr = np.array([[model.jnt_dofadr[j] for j in js] for js in joints])
        self.hand_lo = np.array([[model.jnt_range[j, 0] for j in js] for js in joints])
        self.hand_hi = np.array([[model.jnt_range[j, 1] for j in js] for js in joints])
        self.finger_act = np.array(
            [[model.actuator(f"{p}robot0:{a}").id for a in FINGER_ACTUATORS] for p in prefixes]
        )
        self.finger_lo = model.actuator_ctrlrange[self.finger_act, 0]
        self.finger_hi = model.actuator_ctrlrange[self.finger_act, 1]
        self.base_act: list[NDArray[np.int64] | None] = []
        self.base_scale: list[F64 | None] = []
        self.base_qadr: list[NDArray[np.int64] | None] = []
        for h in self.config.hands:
            if h.free_base:
                names = ("x", "y", "z", "rx", "ry", "rz")
                self.base_act.append(np.array([model.actuator(f"{h.prefix}A_base_{n}").id for n in names]))
                self.base_qadr.append(
                    np.array([model.jnt_qposadr[jid(f"{h.prefix}base_{n}")] for n in names])
                )
                r, a = h.base_pos_range, h.base_rot_range
                self.base_scale.append(np.array([r, r, r, a, a, a]))
            else:
                self.base_act.append(None)
                self.base_qadr.append(None)
                self.base_scale.append(None)

        def sens(name: str) -> NDArray[np.int64]:
            s = model.sensor(name)
            return np.arange(model.sensor_adr[s.id], model.sensor_adr[s.id] + model.sensor_dim[s.id])

        xyzw = np.array([1, 2, 3, 0])
        self.s_tips, self.s_ft, self.s_jfrc = [], [], []
        self.s_mount_pos, self.s_mount_quat, self.s_palm = [], [], []
        for p in prefixes:
            tips, ft = [], []
            for k in range(5):
                tips += [sens(f"{p}tip{k}_pos"), sens(f"{p}tip{k}_quat")[xyzw]]
                tips += [sens(f"{p}tip{k}_linvel"), sens(f"{p}tip{k}_angvel")]
                ft += [sens(f"{p}tip{k}_force"), sens(f"{p}tip{k}_torque")]
            self.s_tips.append(np.concatenate(tips))
            self.s_ft.append(np.concatenate(ft))
            self.s_jfrc.append(np.concatenate([sens(f"{p}jfrc_{j}") for j in HAND_JOINTS]))
            self.s_mount_pos.append(sens(f"{p}mount_pos"))
            self.s_mount_quat.append(sens(f"{p}mount_quat"))
            self.s_palm.append(sens(f"{p}palm_pos"))
        self.s_palm_all = np.stack(self.s_palm)  # [n_hands, 3]
        self._jfrc_cols = np.concatenate(self.s_jfrc)
        self._hand_dof_cols = self.hand_dadr.ravel()
        self.obj_qadr = np.array([model.jnt_qposadr[jid(f"object{k}:joint")] for k in range(self.n_objects)])
        self.obj_vadr = np.array([model.jnt_dofadr[jid(f"object{k}:joint")] for k in range(self.n_objects)])
        self.goal_qadr = np.array([model.jnt_qposadr[jid(f"goal{k}:joint")] for k in range(self.n_objects)])
        self._obj_pos_cols = self.obj_qadr[:, None] + np.arange(3)
        self._obj_quat_cols = self.obj_qadr[:, None] + np.arange(3, 7)
        self._obj_pos0 = np.array([obj.pos for obj in self.config.objects], dtype=np.float64)
        self._goal_pos0 = np.array([obj.goal_pos for obj in self.config.objects], dtype=np.float64)
        self._marker_pos0 = self._goal_pos0 + np.array([obj.marker_offset for obj in self.config.objects])
        self._plan_ctrl()
        self._plan_obs()

    # ------------------------------------------------------------------ actions
    def actions_to_ctrl(self, actions: F64) -> F64:
        """``[N, act_dim]`` actions in [-1, 1] -> ``[N, nu]`` actuator targets.

        Fingers: absolute targets ``lo + (a + 1)/2·(hi − lo)``. Free base: ``a·range`` offsets.
        Each actuator reads one action column, so this is one gather and an affine map.
        """
        ctrl = actions[:, self._ctrl_src]
        ctrl *= self._ctrl_scale
        ctrl += self._ctrl_offset
        return ctrl

    def _plan_ctrl(self) -> None:
        assert self.model is not None
        nu = self.model.nu
        src = np.zeros(nu, dtype=np.int64)
        scale, offset = np.zeros(nu), np.zeros(nu)
        self._finger_cols = np.stack(
            [
                np.arange(off + n - 20, off + n)
                for off, n in zip(self._act_offset[:-1], self._hand_act, strict=True)
            ]
        )
        src[self.finger_act] = self._finger_cols
        scale[self.finger_act] = 0.5 * (self.finger_hi - self.finger_lo)
        offset[self.finger_act] = 0.5 * (self.finger_hi + self.finger_lo)
        for h in range(self.n_hands):
            ids, base_scale = self.base_act[h], self.base_scale[h]
            if ids is not None and base_scale is not None:
                src[ids] = self._act_offset[h] + np.arange(6)
                scale[ids] = base_scale
        if not np.all(scale > 0):
            raise AssertionError(f"{self.name}: an actuator has no action column")
        self._ctrl_src, self._ctrl_scale, self._ctrl_offset = src, scale, offset

    def base_action_cols(self) -> NDArray[np.int64]:
        """Action columns that drive free bases (empty for fixed-base tasks)."""
        cols = [
            np.arange(off, off + 6)
            for off, h in zip(self._act_offset[:-1], self.config.hands, strict=True)
            if h.free_base
        ]
        return np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)

    def hand_actions(self, actions: F64) -> F64:
        """The 20 finger actions of each hand, ``[N, n_hands, 20]``."""
        return actions[:, self._finger_cols]

    # ------------------------------------------------------------------ reset
    def sample_reset(self, rng: np.random.Generator) -> ResetSample:
        """A new episode start for one environment: hand joints, object and goal poses.

        One draw of uniforms per reset (joints, then per object 3 position and 2 + 2 rotation
        numbers), so a reset costs a few microseconds of Python.
        """
        assert self.model is not None
        cfg = self.config
        n_joint = self.hand_lo.size
        u = rng.random(n_joint + 7 * self.n_objects)
        qpos = self.model.qpos0.copy()
        if cfg.dof_noise > 0:
            lo, hi = self.hand_lo.ravel(), self.hand_hi.ravel()
            qpos[self.hand_qadr.ravel()] = cfg.dof_noise * (lo + u[:n_joint] * (hi - lo))
        goal_pos = self._goal_pos0.copy()
        goal_quat = np.zeros((self.n_objects, 4))
        for k, obj in enumerate(cfg.objects):
            r = 2.0 * u[n_joint + 7 * k : n_joint + 7 * (k + 1)] - 1.0  # 7 numbers in [-1, 1)
            a, g = self.obj_qadr[k], self.goal_qadr[k]
            qpos[a : a + 3] = self._obj_pos0[k] + cfg.pos_noise * r[:3]
            qpos[a + 3 : a + 7] = _rotation(obj.rotation, r[3], r[4])
            goal_quat[k] = _rotation(obj.rotation, r[5], r[6])
            qpos[g : g + 3] = self._marker_pos0[k]
            qpos[g + 3 : g + 7] = goal_quat[k]
        return ResetSample(qpos=qpos, goal_pos=goal_pos, goal_quat=goal_quat)

    def sample_goal_quat(self, k: int, rng: np.random.Generator) -> F64:
        """A new goal orientation for object ``k`` (ShadowHand draws one after each goal reached)."""
        r = 2.0 * rng.random(2) - 1.0
        return _rotation(self.config.objects[k].rotation, r[0], r[1])

    # ------------------------------------------------------------------ batched reads
    def joint_pos(self, qpos: F64) -> F64:
        """Hand joint positions scaled to [-1, 1] by the joint limits, ``[N, n_hands, 24]``."""
        q = qpos[:, self.hand_qadr]
        return np.clip((2.0 * q - self.hand_hi - self.hand_lo) / (self.hand_hi - self.hand_lo), -1.0, 1.0)

    def object_pose(self, qpos: F64) -> tuple[F64, F64]:
        """Object positions ``[N, n_obj, 3]`` and wxyz orientations ``[N, n_obj, 4]``."""
        return qpos[:, self._obj_pos_cols], qpos[:, self._obj_quat_cols]  # MuJoCo keeps them unit

    def palm_points(self, sensordata: F64) -> F64:
        """Bi-DexHands ``hand_pos`` of each hand, ``[N, n_hands, 3]``."""
        return sensordata[:, self.s_palm_all]

    def goal_errors(self, st: BatchState) -> tuple[F64, F64, F64, F64]:
        """``d [N, n_obj]``, ``rot [N, n_obj]``, object positions and orientations."""
        pos, quat = self.object_pose(st.qpos)
        d = np.linalg.norm(st.goal_pos - pos, axis=-1)
        rot = R.rotation_distance(quat, st.goal_quat)
        return d, rot, pos, quat

    # ------------------------------------------------------------------ observation
    # The observation is planned once at `bind`: a list of segments over a per-step source row
    # ``[qpos | qvel | sensordata | actions | goal_pos | goal_quat]``. Linear segments become one
    # gather-scale-offset; the few nonlinear ones (root Euler angles, world angular velocity,
    # quaternion difference) are computed batched afterwards.

    def _hand_segments(self, h: int) -> list[Segment]:
        """Bi-DexHands' per-hand block, in order (see the module docstring)."""
        lo, hi = self.hand_lo[h], self.hand_hi[h]
        segs: list[Segment] = [
            Segment("jpos", self.hand_qadr[h] + self._src["qpos"], 2.0 / (hi - lo), -(hi + lo) / (hi - lo)),
            Segment("lin", self.hand_dadr[h] + self._src["qvel"], DOF_VEL_SCALE),
            Segment("lin", self.s_jfrc[h] + self._src["sens"], DOF_FORCE_SCALE),
            Segment("lin", self.s_tips[h] + self._src["sens"]),
            Segment("lin", self.s_ft[h] + self._src["sens"], FT_FORCE_SCALE),
        ]
        if self.config.hands[h].free_base:
            segs.append(Segment("lin", self.s_mount_pos[h] + self._src["sens"]))
            segs.append(Segment("euler", self.s_mount_quat[h] + self._src["sens"]))
        off = self._act_offset[h]
        segs.append(Segment("lin", np.arange(off, off + self._hand_act[h]) + self._src["act"]))
        return segs

    def _object_segments(self, k: int) -> list[Segment]:
        """Object pose 7 (xyzw), linvel 3, 0.2·angvel 3 (world), goal pose 7, ``q_obj ⊗ q_goal*`` 4."""
        q, v = self.obj_qadr[k] + self._src["qpos"], self.obj_vadr[k] + self._src["qvel"]
        gq = self._src["goal_quat"] + 4 * k + np.arange(4)
        wxyz = q + np.arange(3, 7)
        return [
            Segment("lin", q + np.array([0, 1, 2, 4, 5, 6, 3])),
            Segment("lin", v + np.arange(3)),
            Segment("angvel", wxyz, aux=v + np.arange(3, 6)),
            Segment("lin", self._src["goal_pos"] + 3 * k + np.arange(3)),
            Segment("lin", gq[[1, 2, 3, 0]]),
            Segment("qdiff", wxyz, aux=gq),
        ]

    def _obs_segments(self) -> list[Segment]:
        """Bimanual layout: hand 0 block, hand 1 block, then one block per object."""
        segs: list[Segment] = []
        for h in range(self.n_hands):
            segs += self._hand_segments(h)
        for k in range(self.n_objects):
            segs += self._object_segments(k)
        return segs

    def _plan_obs(self) -> None:
        assert self.model is not None
        m = self.model
        sizes = {"qpos": m.nq, "qvel": m.nv, "sens": m.nsensordata, "act": self.act_dim,
                 "goal_pos": 3 * self.n_objects, "goal_quat": 4 * self.n_objects}  # fmt: skip
        self._src, at = {}, 0
        for key, size in sizes.items():
            self._src[key] = at
            at += size
        src, scale, offset = [], [], []
        self._jpos_cols: list[NDArray[np.int64]] = []
        nonlinear: dict[str, list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]]] = {
            "euler": [], "angvel": [], "qdiff": []
        }  # fmt: skip
        col = 0
        for seg in self._obs_segments():
            width = {"euler": 3, "angvel": 3, "qdiff": 4}.get(seg.kind, len(seg.src))
            cols = np.arange(col, col + width)
            if seg.kind in nonlinear:
                nonlinear[seg.kind].append((cols, seg.src, seg.aux))
                src.append(np.zeros(width, dtype=np.int64))
                scale.append(np.zeros(width))
                offset.append(np.zeros(width))
            else:
                if seg.kind == "jpos":
                    self._jpos_cols.append(cols)
                src.append(seg.src)
                scale.append(np.broadcast_to(seg.scale, (width,)))
                offset.append(np.broadcast_to(seg.offset, (width,)))
            col += width
        if col != self.obs_dim:
            raise AssertionError(f"{self.name}: observation plan has {col} columns, expected {self.obs_dim}")
        self._lin_src = np.concatenate(src)
        self._lin_scale = np.concatenate(scale)
        self._lin_offset = np.concatenate(offset)
        self._obs_joint_cols = np.stack(self._jpos_cols)  # [n_hands, 24]
        self._nonlinear = {
            kind: tuple(np.stack(parts) for parts in zip(*entries, strict=True))
            for kind, entries in nonlinear.items()
            if entries
        }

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
        obs = src[:, self._lin_src]
        obs *= self._lin_scale
        obs += self._lin_offset
        jc = self._obs_joint_cols
        obs[:, jc] = np.clip(obs[:, jc], -1.0, 1.0)
        if "euler" in self._nonlinear:
            cols, quat, _ = self._nonlinear["euler"]
            obs[:, cols] = R.euler_xyz(src[:, quat])
        if "angvel" in self._nonlinear:
            cols, quat, local = self._nonlinear["angvel"]  # free-joint angular velocity is body-local
            obs[:, cols] = OBJ_ANGVEL_SCALE * R.quat_rotate(src[:, quat], src[:, local])
        if "qdiff" in self._nonlinear:
            cols, quat, goal = self._nonlinear["qdiff"]
            obs[:, cols] = R.wxyz_to_xyzw(R.quat_mul(src[:, quat], R.quat_conj(src[:, goal])))
        np.clip(obs, -OBS_CLIP, OBS_CLIP, out=obs)
        return obs.astype(np.float32)

    def hand_torques(self, st: BatchState) -> F64:
        """Actuator force at each hand joint (the ``jfrc`` sensors, MuJoCo's ``qfrc_actuator`` at
        the joint's dof), ``[N, n_hands * 24]`` in N·m, hands in order, joints as `HAND_JOINTS`."""
        return st.sensordata[:, self._jfrc_cols]

    def hand_qvel(self, st: BatchState) -> F64:
        """Hand joint velocities in rad/s, ``[N, n_hands * 24]``, the same columns as `hand_torques`,
        so that ``(hand_torques * hand_qvel).sum(-1)`` is the actuators' mechanical power."""
        return st.qvel[:, self._hand_dof_cols]

    def obs_joint_pos(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """The scaled joint positions inside observations, ``[N, n_hands, 24]`` (equal to `joint_pos`)."""
        return obs[:, self._obs_joint_cols]

    def _hand_obs_sizes(self) -> list[int]:
        return [
            24 * 3 + 65 + 30 + (6 if h.free_base else 0) + n
            for h, n in zip(self.config.hands, self._hand_act, strict=True)
        ]

    def _obs_dim(self) -> int:
        return sum(self._hand_obs_sizes()) + 24 * self.n_objects

    # ------------------------------------------------------------------ reward hooks
    def evaluate(self, st: BatchState) -> StepResult:
        """Reward, success (this step, before latching) and termination from the post-step batch."""
        d, rot, pos, _ = self.goal_errors(st)
        return StepResult(
            reward=self._get_reward(d, rot, st),
            success=self._get_success(d, rot),
            terminated=self._get_terminated(pos, st),
            goal_reached=np.zeros(st.qpos.shape[0], dtype=bool),
        )

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        raise NotImplementedError

    def _get_success(self, d: F64, rot: F64) -> BOOL:
        raise NotImplementedError

    def _get_terminated(self, obj_pos: F64, st: BatchState) -> BOOL:
        raise NotImplementedError
