"""The task contract: a scene description, and batched pure functions for reset, observation and reward.

A task is a `TaskConfig` (hands, objects, episode length, reset noise) plus three private hooks in
the style of MuJoCo Playground: `Task._get_reward`, `Task._get_success` and `Task._get_terminated`.
Everything works on batch arrays (``[N, ...]``, one row per environment) built from ``qpos``,
``qvel`` and ``sensordata`` only, so a GPU backend (MJX / MuJoCo Warp) can sit behind the same code.

The index tables of the bound model are one frozen `IndexTables` (`sim.tasks.indices`, ``Task.index``);
the observation layout, Bi-DexHands' ``compute_full_state`` (docs/sim.md, "Observations"), is planned
and evaluated in `sim.tasks.observations`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim import rotations as R
from sim.hands import SUBSTEPS, HandPlacement, add_hand, new_scene
from sim.objects import add_goal, add_object, add_table
from sim.tasks.indices import IndexTables
from sim.tasks.observations import ObsPlan, Segment, hand_segments, object_segments, source_offsets

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]

FINGERTIP_OFFSET = np.array([0.0, 0.0, 0.02])
"""Bi-DexHands' reward fingertip point in the distal body's frame (rewards' ``fd``)."""


@dataclass(frozen=True)
class ObjectSlot:
    """One manipulated object: its kind, start position, target position and rotation sampler.

    ``rotation`` is ``"random"`` (Bi-DexHands ``randomize_rotation``), ``"pen"``
    (``randomize_rotation_pen``) or ``"none"`` (the fixed orientation ``quat``, for objects that start
    at rest on a table); it draws both the start and the goal orientation.
    ``marker_offset`` displaces only the drawn goal marker (ShadowHand shows it beside the hand).
    """

    kind: str
    pos: tuple[float, float, float]
    goal_pos: tuple[float, float, float]
    rotation: str = "random"
    marker_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    """Start and goal orientation (wxyz) when ``rotation`` is ``"none"``."""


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
    table: tuple[float, float, float] | None = None
    """A static table of these full extents (x, y, z) m with its top at z, centred at x = y = 0
    (Bi-DexHands' ``create_box``); None for no table."""
    table_center: tuple[float, float] = (0.0, 0.0)
    """Floor point (x, y) under the table's centre."""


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
    score: F64
    """``[N]`` best success score of the episode so far, in [0, 1] (`StepResult.score`)."""


@dataclass
class StepResult:
    """What a task computes from a batch after a step."""

    reward: F64
    success: BOOL
    terminated: BOOL
    goal_reached: BOOL = field(default_factory=lambda: np.zeros(0, dtype=bool))
    score: F64 = field(default_factory=lambda: np.zeros(0))
    """This step's success score in [0, 1] where a task gives partial credit (PushBlock: 0.5 for one
    block of two); empty means ``success`` as 0/1."""


@dataclass
class ResetSample:
    """A fresh episode start for one environment."""

    qpos: F64
    goal_pos: F64
    goal_quat: F64


def _rotation(kind: str, r0: float, r1: float) -> F64:
    """Bi-DexHands' start/goal orientation samplers from two numbers in [-1, 1] (scalar, fast path).

    ``random``: ``q(x, π·r0) ⊗ q(y, π·r1)``; ``pen``: ``q(x, π/2 + 0.3·r0) ⊗ q(z, π·r0)``
    (``none`` is the slot's fixed ``quat``, `ObjectSlot`).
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
    # set by `bind`
    index: IndexTables
    _src: dict[str, int]
    _obs_plan: ObsPlan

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
        if self.config.table is not None:
            add_table(scene, self.config.table, center=self.config.table_center)
        for hand in self.config.hands:
            add_hand(scene, hand)
        for k, obj in enumerate(self.config.objects):
            add_object(scene, f"object{k}", obj.kind, obj.pos, obj.quat)
            marker = tuple(np.add(obj.goal_pos, obj.marker_offset))
            add_goal(scene, f"goal{k}", obj.kind, marker, obj.quat)
        return scene

    def build_model(self) -> mujoco.MjModel:
        """Compile the scene and bind the index tables the batched hooks use."""
        model = self.build_spec().compile()
        self.bind(model)
        return model

    def bind(self, model: mujoco.MjModel) -> None:
        """Precompute qpos/qvel/sensor/actuator index arrays for `model`, then the action and
        observation plans."""
        self.model = model
        self.index = IndexTables.from_model(model, self.config)
        self._plan_ctrl()
        self._src = source_offsets(model, self.act_dim, self.n_objects)
        self._obs_plan = ObsPlan.build(self._obs_segments(), self.obs_dim, self.name)

    # The index tables other code reads by their old names (worker/gold.py, sim/vec.py, tests).
    @property
    def hand_qadr(self) -> NDArray[np.int64]:
        return self.index.hand_qadr

    @property
    def hand_dadr(self) -> NDArray[np.int64]:
        return self.index.hand_dadr

    @property
    def hand_lo(self) -> F64:
        return self.index.hand_lo

    @property
    def hand_hi(self) -> F64:
        return self.index.hand_hi

    @property
    def base_qadr(self) -> tuple[NDArray[np.int64] | None, ...]:
        return self.index.base_qadr

    @property
    def s_tips(self) -> tuple[NDArray[np.int64], ...]:
        return self.index.s_tips

    @property
    def s_mount_pos(self) -> tuple[NDArray[np.int64], ...]:
        return self.index.s_mount_pos

    @property
    def obj_qadr(self) -> NDArray[np.int64]:
        return self.index.obj_qadr

    @property
    def goal_qadr(self) -> NDArray[np.int64]:
        return self.index.goal_qadr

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
        ix = self.index
        src = np.zeros(nu, dtype=np.int64)
        scale, offset = np.zeros(nu), np.zeros(nu)
        self._finger_cols = np.stack(
            [
                np.arange(off + n - 20, off + n)
                for off, n in zip(self._act_offset[:-1], self._hand_act, strict=True)
            ]
        )
        src[ix.finger_act] = self._finger_cols
        scale[ix.finger_act] = 0.5 * (ix.finger_hi - ix.finger_lo)
        offset[ix.finger_act] = 0.5 * (ix.finger_hi + ix.finger_lo)
        for h in range(self.n_hands):
            ids, base_scale = ix.base_act[h], ix.base_scale[h]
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
        ix = self.index
        n_joint = ix.hand_lo.size
        u = rng.random(n_joint + 7 * self.n_objects)
        qpos = self.model.qpos0.copy()
        if cfg.dof_noise > 0:
            lo, hi = ix.hand_lo.ravel(), ix.hand_hi.ravel()
            qpos[ix.hand_qadr.ravel()] = cfg.dof_noise * (lo + u[:n_joint] * (hi - lo))
        goal_pos = ix.goal_pos0.copy()
        goal_quat = np.zeros((self.n_objects, 4))
        for k, obj in enumerate(cfg.objects):
            r = 2.0 * u[n_joint + 7 * k : n_joint + 7 * (k + 1)] - 1.0  # 7 numbers in [-1, 1)
            a, g = ix.obj_qadr[k], ix.goal_qadr[k]
            qpos[a : a + 3] = ix.obj_pos0[k] + cfg.pos_noise * r[:3]
            if obj.rotation == "none":
                qpos[a + 3 : a + 7] = goal_quat[k] = obj.quat
            else:
                qpos[a + 3 : a + 7] = _rotation(obj.rotation, r[3], r[4])
                goal_quat[k] = _rotation(obj.rotation, r[5], r[6])
            qpos[g : g + 3] = ix.marker_pos0[k]
            qpos[g + 3 : g + 7] = goal_quat[k]
        return ResetSample(qpos=qpos, goal_pos=goal_pos, goal_quat=goal_quat)

    def sample_goal_quat(self, k: int, rng: np.random.Generator) -> F64:
        """A new goal orientation for object ``k`` (ShadowHand draws one after each goal reached)."""
        obj = self.config.objects[k]
        if obj.rotation == "none":
            return np.array(obj.quat)
        r = 2.0 * rng.random(2) - 1.0
        return _rotation(obj.rotation, r[0], r[1])

    # ------------------------------------------------------------------ batched reads
    def joint_pos(self, qpos: F64) -> F64:
        """Hand joint positions scaled to [-1, 1] by the joint limits, ``[N, n_hands, 24]``."""
        ix = self.index
        q = qpos[:, ix.hand_qadr]
        return np.clip((2.0 * q - ix.hand_hi - ix.hand_lo) / (ix.hand_hi - ix.hand_lo), -1.0, 1.0)

    def object_pose(self, qpos: F64) -> tuple[F64, F64]:
        """Object positions ``[N, n_obj, 3]`` and wxyz orientations ``[N, n_obj, 4]``."""
        return qpos[:, self.index.obj_pos_cols], qpos[:, self.index.obj_quat_cols]  # MuJoCo keeps them unit

    def palm_points(self, sensordata: F64) -> F64:
        """Bi-DexHands ``hand_pos`` of each hand, ``[N, n_hands, 3]``."""
        return sensordata[:, self.index.s_palm_all]

    def fingertip_points(self, sensordata: F64) -> F64:
        """Bi-DexHands' fingertip points (distal body + 0.02 m along its local z), ``[N, n_hands, 5, 3]``."""
        ix = self.index
        pos, quat = sensordata[:, ix.s_tip_pos], sensordata[:, ix.s_tip_quat]
        return pos + R.quat_rotate(quat, np.broadcast_to(FINGERTIP_OFFSET, pos.shape))

    def goal_errors(self, st: BatchState) -> tuple[F64, F64, F64, F64]:
        """``d [N, n_obj]``, ``rot [N, n_obj]``, object positions and orientations."""
        pos, quat = self.object_pose(st.qpos)
        d = np.linalg.norm(st.goal_pos - pos, axis=-1)
        rot = R.rotation_distance(quat, st.goal_quat)
        return d, rot, pos, quat

    # ------------------------------------------------------------------ observation
    # Planned once at `bind` (`sim.tasks.observations`); a task may reorder the blocks by
    # overriding `_obs_segments` (ShadowHand).

    def _hand_segments(self, h: int) -> list[Segment]:
        """Bi-DexHands' per-hand block, in order (`sim.tasks.observations.hand_segments`)."""
        free = self.config.hands[h].free_base
        return hand_segments(self.index, self._src, h, free, self._act_offset[h], self._hand_act[h])

    def _object_segments(self, k: int) -> list[Segment]:
        """Object pose 7 (xyzw), linvel 3, 0.2·angvel 3 (world), goal pose 7, ``q_obj ⊗ q_goal*`` 4."""
        return object_segments(self.index, self._src, k)

    def _obs_segments(self) -> list[Segment]:
        """Bimanual layout: hand 0 block, hand 1 block, then one block per object."""
        segs: list[Segment] = []
        for h in range(self.n_hands):
            segs += self._hand_segments(h)
        for k in range(self.n_objects):
            segs += self._object_segments(k)
        return segs

    def observe(self, st: BatchState) -> NDArray[np.float32]:
        """Observations ``[N, obs_dim]`` float32, clipped to ±5."""
        return self._obs_plan.observe(st)

    def hand_torques(self, st: BatchState) -> F64:
        """Actuator force at each hand joint (the ``jfrc`` sensors, MuJoCo's ``qfrc_actuator`` at
        the joint's dof), ``[N, n_hands * 24]`` in N·m, hands in order, joints as `HAND_JOINTS`."""
        return st.sensordata[:, self.index.jfrc_cols]

    def hand_qvel(self, st: BatchState) -> F64:
        """Hand joint velocities in rad/s, ``[N, n_hands * 24]``, the same columns as `hand_torques`,
        so that ``(hand_torques * hand_qvel).sum(-1)`` is the actuators' mechanical power."""
        return st.qvel[:, self.index.hand_dof_cols]

    def obs_joint_pos(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """The scaled joint positions inside observations, ``[N, n_hands, 24]`` (equal to `joint_pos`)."""
        return obs[:, self._obs_plan.joint_cols]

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
