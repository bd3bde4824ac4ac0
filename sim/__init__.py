"""MuJoCo dual Shadow Hand tasks: scenes, batched stepping, rendering and video encoding.

`sim` knows nothing of the database or the queue; the worker drives it.

Public API: `make(task, num_envs, seed)` -> `sim.vec.VecEnv`, `list_tasks()`, `build_model(task)`,
`SEEN_TASKS` and `UNSEEN_TASKS` (the paper's split of the registered tasks), `OPTIONAL_TASKS` (the
registered tasks in neither list) and
`sim.rollout.scripted_rollout`. Importing `sim` registers every task with Gymnasium as
``DexPrefs/<Task>-v0``.
"""

from sim.registry import (
    OPTIONAL_TASKS,
    SEEN_TASKS,
    UNSEEN_TASKS,
    build_model,
    gym_id,
    list_tasks,
    make,
    register_gymnasium,
)

register_gymnasium()

from sim import rollout  # noqa: E402

__all__ = [
    "OPTIONAL_TASKS",
    "SEEN_TASKS",
    "UNSEEN_TASKS",
    "build_model",
    "gym_id",
    "list_tasks",
    "make",
    "rollout",
]
