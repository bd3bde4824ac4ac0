"""Demo data: real hand videos to label on first start.

Scripted, smoothly perturbed open-loop policies (``sim.rollout.scripted_rollout``; they do not solve
the tasks) are rolled out on a few tasks, stored as trajectories through the same code as an
upload, rendered to clips, and paired into one train batch.
"""

from __future__ import annotations

import io
import itertools

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from server.artifacts import ArtifactStore
from server.config import Settings
from server.db.models import BatchPurpose
from server.db.session import Database
from server.schemas.batches import BatchCreate
from server.services.batches import create_batch
from server.services.trajectories import create_uploaded

DEMO_TASKS = ("HandOver", "CatchUnderarm", "ShadowHand")
PAIRS_PER_TASK = 8

DESCRIPTION = (
    "Demo data: {n} clips of scripted, randomly perturbed hand motions on {tasks} "
    "(not trained policies; they do not solve the tasks), paired into a train batch of {pairs} pairs, "
    "plus {gold} gold pairs (a clip against a copy of itself with shaking joints)."
)


def run(settings: Settings, console: Console, tasks: tuple[str, ...] = DEMO_TASKS) -> int:
    """Create the demo batch; returns its id."""
    import sim
    from worker.gold import make_gold_batch
    from worker.rendering import render_stored_trajectory

    known = set(sim.list_tasks())
    chosen = [t for t in tasks if t in known]
    if not chosen:
        raise RuntimeError(f"none of the demo tasks {tasks} is registered (known: {sorted(known)})")
    db = Database(settings)
    store = ArtifactStore(settings.artifacts_dir)
    ids: dict[str, list[int]] = {task: [] for task in chosen}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    try:
        with Progress(*columns, console=console) as progress:
            total = len(chosen) * settings.demo_seeds_per_task
            rolling = progress.add_task("demo: roll out", total=total)
            for task in chosen:
                for seed in range(settings.demo_seeds_per_task):
                    arrays = sim.rollout.scripted_rollout(task, seed=seed, max_steps=settings.demo_max_steps)
                    buffer = io.BytesIO()
                    np.savez(buffer, **arrays)
                    with db.session() as session:
                        trajectory = create_uploaded(
                            session, store, task, f"demo-scripted-{seed}", buffer.getvalue(), video=None
                        )
                    ids[task].append(trajectory.id)
                    progress.advance(rolling)
            rendering = progress.add_task("demo: render clips", total=total)
            for task_ids in ids.values():
                for trajectory_id in task_ids:
                    render_stored_trajectory(db, store, trajectory_id)
                    progress.advance(rendering)
        # Spread the pairs over many seed combinations rather than pairing one seed with all others.
        pairs = [
            pair
            for task_ids in ids.values()
            for pair in list(itertools.combinations(task_ids, 2))[::2][:PAIRS_PER_TASK]
        ]
        with db.session() as session:
            batch = create_batch(
                session, BatchCreate(purpose=BatchPurpose.train, pairs=pairs), settings.labels_per_pair, None
            )
        # A few gold pairs (a clip against itself with shaking joints), so label quality shows too.
        gold_sources = [task_ids[0] for task_ids in ids.values()]
        make_gold_batch(db, store, gold_sources, labels_per_pair=settings.labels_per_pair)
    finally:
        db.dispose()
    console.print(
        DESCRIPTION.format(
            n=sum(map(len, ids.values())), tasks=", ".join(chosen), pairs=len(pairs), gold=len(chosen)
        )
    )
    return batch.id
