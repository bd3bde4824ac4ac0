from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import Batch, BatchPurpose, Pair


def add_with_pairs(
    session: Session,
    purpose: BatchPurpose,
    labels_per_pair: int,
    pairs: list[tuple[str, int, int, int | None]],
    created_by_id: int | None,
    iteration_id: int | None,
    *,
    pair_selection: str = "uniform",
    uniform_share: float | None = None,
    selection: Sequence[tuple[float, bool]] | None = None,
) -> Batch:
    """A batch and its pairs ``(task, trajectory_a_id, trajectory_b_id, gold_preferred_id)`` in one go.

    A scored selection also gives, per pair in the same order, ``(selection_score, selected_uniformly)``."""
    if selection is not None and len(selection) != len(pairs):
        raise ValueError(f"{len(selection)} selection scores for {len(pairs)} pairs")
    batch = Batch(
        purpose=purpose,
        size=len(pairs),
        labels_per_pair=labels_per_pair,
        created_by_id=created_by_id,
        iteration_id=iteration_id,
        pair_selection=pair_selection,
        uniform_share=uniform_share,
    )
    session.add(batch)
    session.flush()
    now = utcnow()
    rows = [
        {
            "batch_id": batch.id,
            "task": task,
            "trajectory_a_id": a,
            "trajectory_b_id": b,
            "labels_wanted": labels_per_pair,
            "labels_missing": labels_per_pair,
            "gold_preferred_id": gold,
            "created_at": now,
            "selection_score": None if selection is None else float(selection[i][0]),
            "selected_uniformly": None if selection is None else bool(selection[i][1]),
        }
        for i, (task, a, b, gold) in enumerate(pairs)
    ]
    for start in range(0, len(rows), 5000):
        session.execute(insert(Pair), rows[start : start + 5000])
    return batch


def trajectory_ids_by_first_pair(session: Session, batch_id: int) -> list[int]:
    """The trajectories shown in the batch's pairs, each once, in the order of the first pair that
    shows it (pair id, then side a before b)."""
    rows = session.execute(
        select(Pair.trajectory_a_id, Pair.trajectory_b_id).where(Pair.batch_id == batch_id).order_by(Pair.id)
    )
    return list(dict.fromkeys(t for row in rows for t in row))


def trajectory_pairs(session: Session, batch_id: int) -> list[tuple[int, int]]:
    """``(trajectory_a_id, trajectory_b_id)`` of each of the batch's pairs (repeats left out), by pair id."""
    rows = session.execute(
        select(Pair.trajectory_a_id, Pair.trajectory_b_id)
        .where(Pair.batch_id == batch_id, Pair.repeat_of_id.is_(None))
        .order_by(Pair.id)
    )
    return [(int(a), int(b)) for a, b in rows]
