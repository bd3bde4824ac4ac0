"""The task registry: `make`, `list_tasks`, `build_model`, and Gymnasium registration.

Every task is registered with Gymnasium as ``DexPrefs/<Task>-v0`` (a `gymnasium.Env`, and a
`gymnasium.vector.VectorEnv` through ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``).
"""

from __future__ import annotations

import mujoco

from sim.tasks.articulated import DoorCloseInward, DoorCloseOutward, DoorOpenInward, DoorOpenOutward, Switch
from sim.tasks.base import Task
from sim.tasks.catch import (
    CatchAbreast,
    CatchAbreastPen,
    CatchOver2Underarm,
    CatchUnderarm,
    CatchUnderarmPen,
    TwoCatchAbreast,
    TwoCatchUnderarm,
)
from sim.tasks.free_articulated import BottleCap, Pen, Scissors
from sim.tasks.grasp_and_place import GraspAndPlace, GraspAndPlaceEgg
from sim.tasks.hand_over import HandOver
from sim.tasks.kettle import Kettle
from sim.tasks.lift_underarm import LiftUnderarm
from sim.tasks.shadow_hand import ReOrientation, ShadowHand
from sim.tasks.swing_cup import SwingCup
from sim.tasks.table import BlockStack, PushBlock
from sim.vec import VecEnv

TASKS: dict[str, type[Task]] = {
    cls.name: cls
    for cls in (
        ShadowHand,
        HandOver,
        CatchUnderarm,
        CatchOver2Underarm,
        CatchAbreast,
        TwoCatchUnderarm,
        CatchUnderarmPen,
        CatchAbreastPen,
        TwoCatchAbreast,
        PushBlock,
        BlockStack,
        GraspAndPlace,
        GraspAndPlaceEgg,
        LiftUnderarm,
        Switch,
        DoorOpenOutward,
        DoorOpenInward,
        DoorCloseInward,
        Pen,
        Scissors,
        BottleCap,
        DoorCloseOutward,
        SwingCup,
        Kettle,
        ReOrientation,
    )
}

SEEN_TASKS = (
    "ShadowHand",
    "HandOver",
    "CatchUnderarm",
    "CatchOver2Underarm",
    "CatchAbreast",
    "TwoCatchUnderarm",
    "PushBlock",
    "BlockStack",
    "GraspAndPlace",
    "LiftUnderarm",
    "Switch",
    "DoorOpenOutward",
    "DoorOpenInward",
    "DoorCloseInward",
    "Pen",
    "Scissors",
    "BottleCap",
)
UNSEEN_TASKS = ("CatchUnderarmPen", "CatchAbreastPen", "TwoCatchAbreast", "GraspAndPlaceEgg")
OPTIONAL_TASKS = ("DoorCloseOutward", "SwingCup", "Kettle", "ReOrientation")
"""Registered tasks outside the paper's seen and unseen lists (TASKS.md's optional Bi-DexHands tasks):
`list_tasks` includes them; the reports give them no paper split."""

GYM_NAMESPACE = "DexPrefs"


def list_tasks() -> list[str]:
    """Names of every registered task."""
    return list(TASKS)


def get_task(name: str) -> Task:
    """A fresh task object; an unknown name raises `ValueError` listing the known ones."""
    try:
        cls = TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}") from None
    return cls()


def build_model(task: str) -> mujoco.MjModel:
    """The compiled model of one environment's scene (for rendering stored ``qpos``)."""
    return get_task(task).build_model()


def make(
    task: str,
    num_envs: int = 1,
    seed: int = 0,
    *,
    nthread: int | None = None,
    autoreset: bool = True,
    backend: str = "mujoco",
    device: str | None = None,
    warp_buffers: dict[str, int] | None = None,
) -> VecEnv:
    """``num_envs`` environments of ``task``, deterministic under ``seed``.

    ``backend="mujoco"`` (the default) steps them with the C library in ``nthread`` threads;
    ``backend="warp"`` with MuJoCo Warp on ``device`` (``"cpu"``, ``"cuda"``, ``"cuda:N"``), with
    per-world buffers ``warp_buffers={"njmax": ..., "nconmax": ...}`` (`sim.warp_physics`).
    """
    return VecEnv(
        get_task(task),
        num_envs=num_envs,
        seed=seed,
        nthread=nthread,
        autoreset=autoreset,
        backend=backend,
        device=device,
        warp_buffers=warp_buffers,
    )


def gym_id(task: str) -> str:
    """Gymnasium id of a task, ``DexPrefs/<Task>-v0``."""
    return f"{GYM_NAMESPACE}/{task}-v0"


def register_gymnasium() -> None:
    """Register every task with Gymnasium (idempotent)."""
    import gymnasium

    for name in TASKS:
        env_id = gym_id(name)
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="sim.gym_env:DexPrefsEnv",
            vector_entry_point="sim.gym_env:DexPrefsVectorEnv",
            kwargs={"task": name},
            disable_env_checker=False,
        )
