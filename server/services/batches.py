"""Pair batches: what labelers will be shown."""

from __future__ import annotations

from sqlalchemy.orm import Session

from server.db.models import Batch, BatchPurpose
from server.db.session import begin_write
from server.repositories import batches as batches_repo
from server.repositories import iterations as iterations_repo
from server.repositories import trajectories as trajectories_repo
from server.schemas.batches import BatchCreate
from server.services.errors import Invalid


def create_batch(
    session: Session, body: BatchCreate, default_labels_per_pair: int, created_by_id: int | None
) -> Batch:
    """Check every pair (known ids, same task, two different trajectories, each pair once in either
    order) and the iteration it belongs to, then store all or nothing."""
    gold = body.gold_preferred
    if gold is not None and len(gold) != len(body.pairs):
        raise Invalid(f"gold_preferred has {len(gold)} entries for {len(body.pairs)} pairs")
    if body.purpose == BatchPurpose.gold and (gold is None or any(g is None for g in gold)):
        raise Invalid("a gold batch needs gold_preferred: the better trajectory id of every pair")

    if body.iteration_id is not None and iterations_repo.by_id(session, body.iteration_id) is None:
        raise Invalid(f"iteration_id: iteration {body.iteration_id} does not exist")
    ids = [tid for pair in body.pairs for tid in pair]
    known = trajectories_repo.by_ids(session, ids)
    rows: list[tuple[str, int, int, int | None]] = []
    first_index: dict[frozenset[int], int] = {}
    for index, (a, b) in enumerate(body.pairs):
        earlier = first_index.setdefault(frozenset((a, b)), index)
        if earlier != index:
            raise Invalid(f"pairs[{index}]: the same two trajectories as pairs[{earlier}] ({a}, {b})")
        for tid in (a, b):
            if tid not in known:
                raise Invalid(f"pairs[{index}]: trajectory {tid} does not exist")
        if a == b:
            raise Invalid(f"pairs[{index}]: trajectory {a} is paired with itself")
        if known[a].task != known[b].task:
            raise Invalid(
                f"pairs[{index}]: trajectories of different tasks ({a}: {known[a].task}, {b}: {known[b].task})"
            )
        preferred = gold[index] if gold is not None else None
        if preferred is not None and preferred not in (a, b):
            raise Invalid(
                f"gold_preferred[{index}]: {preferred} is not one of the pair's trajectories {a}, {b}"
            )
        rows.append((known[a].task, a, b, preferred))

    begin_write(session)
    batch = batches_repo.add_with_pairs(
        session,
        body.purpose,
        body.labels_per_pair or default_labels_per_pair,
        rows,
        created_by_id,
        body.iteration_id,
    )
    session.commit()
    return batch
