"""A train batch chosen by an RM: the candidates of :func:`worker.pair_candidates.candidate_pairs`
scored by :mod:`worker.training.rm.selection` (``disagreement`` or ``entropy``), the top-scored
ones kept beside a uniformly drawn share, and every pair's score stored with the batch.

The RM is the parent's. An iteration without one (iteration 1) first labels a uniform warm-up
batch (:func:`worker.pair_candidates.warmup_pairs`); an RM trained on every label so far, with the
iteration's ``rm`` config, then scores the candidates the warm-up did not take, and the batch it
chooses holds the rest of ``pairs_per_batch``, all scored (the warm-up was the uniform share)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from server.artifacts import ArtifactStore
from server.db.models import BatchPurpose
from server.db.session import Database, begin_write
from server.repositories import batches as batches_repo
from server.repositories import iterations as repo
from worker.pair_candidates import (
    candidate_pairs,
    labelled_tasks,
    scored_selection,
    train_candidate_rows,
    warmup_pairs,
)
from worker.reward_models import labelled_pairs, rm_trajectory


def select_train_pairs(db: Database, store: ArtifactStore, iteration_id: int) -> dict[str, object]:
    """Make the iteration's scored train batch by its ``pair_selection`` (once: a batch already
    made is returned as it is); raises ValueError when the iteration has no scored selection to
    make."""
    from worker.training.rm.ensemble import RewardEnsemble
    from worker.training.rm.export import load_reward_model
    from worker.training.rm.selection import candidate_probabilities, choose, selection_scores

    with db.session() as session:
        iteration = repo.by_id(session, iteration_id)
        if iteration is None:
            raise ValueError(f"iteration {iteration_id} does not exist")
        warmup = warmup_pairs(session, iteration)
        made = repo.batches_of(session, iteration_id, BatchPurpose.train)
        if len(made) >= (1 if warmup is None else 2):
            return {"batch_id": made[-1].id, "pairs": made[-1].size}
        config = dict(iteration.config)
        if warmup is None:
            parent_rm = scored_selection(session, iteration)
            if parent_rm is None or not parent_rm.path:
                raise ValueError(
                    f"iteration {iteration_id} chooses its pairs uniformly or has no ready parent RM"
                )
            rm_dir, rm_id = store.path(parent_rm.path), f"reward model {parent_rm.id}"
            taken: set[frozenset[int]] = set()
        else:
            if not made:
                raise ValueError(f"iteration {iteration_id} has no warm-up batch yet")
            warmup_path = warmup_rm_path(iteration_id)
            rm_dir, rm_id = store.path(warmup_path), f"warm-up RM {warmup_path}"
            taken = {frozenset(pair) for pair in batches_repo.trajectory_pairs(session, made[0].id)}
        rows, previous = train_candidate_rows(session, iteration)
        ids = sorted({row[0] for row in rows} | {row[0] for row in previous})
        paths = {t.id: t.npz_path for t in repo.trajectories_by_ids(session, ids)}
    strategy = str(config["pair_selection"])
    uniform_share = float(config.get("uniform_share", 0.25)) if warmup is None else 0.0
    wanted = int(config["pairs_per_batch"]) - (warmup or 0)
    tasks = labelled_tasks(config)
    candidates = [
        (task, a, b)
        for task, pairs in candidate_pairs(rows, tasks, previous).items()
        for a, b in pairs
        if frozenset((a, b)) not in taken
    ]
    if not candidates:
        raise ValueError(
            "no pair of trajectories of the same task and different policies"
            + (f" is left after the {len(taken)} warm-up pairs" if taken else "")
        )
    if warmup is not None:
        _train_warmup_rm(db, store, rm_dir, config)
    model = load_reward_model(rm_dir)
    if strategy == "disagreement" and not isinstance(model, RewardEnsemble):
        raise ValueError(
            f"pair_selection disagreement needs the {rm_id} to be an ensemble "
            "(rm.ensemble_size >= 2); a single RM agrees with itself on every pair"
        )
    position = {tid: i for i, tid in enumerate(ids)}
    trajectories = [rm_trajectory(store, paths[tid], tid) for tid in ids]
    probabilities = candidate_probabilities(
        model, trajectories, [(position[a], position[b]) for _, a, b in candidates]
    )
    scores = selection_scores(probabilities, strategy)  # type: ignore[arg-type]
    picked = choose([task for task, _, _ in candidates], scores, wanted, uniform_share, iteration_id)
    with db.session() as session:
        begin_write(session)
        made = repo.batches_of(session, iteration_id, BatchPurpose.train)
        if len(made) >= (1 if warmup is None else 2):  # a concurrent copy of this job made it first
            return {"batch_id": made[-1].id, "pairs": made[-1].size}
        batch = batches_repo.add_with_pairs(
            session,
            BatchPurpose.train,
            int(config.get("labels_per_pair", 1)),
            [(*candidates[i][:3], None) for i, _ in picked],
            None,
            iteration_id,
            pair_selection=strategy,
            uniform_share=uniform_share,
            selection=[(float(scores[i]), uniform) for i, uniform in picked],
        )
        session.commit()
        return {
            "batch_id": batch.id,
            "pairs": len(picked),
            "candidates": len(candidates),
            "scored_by": rm_id,
        }


def warmup_rm_path(iteration_id: int) -> str:
    """Where, in the artifact store, the RM of an iteration's warm-up labels is kept."""
    return f"reward_models/warmup-iteration-{iteration_id}"


def _train_warmup_rm(db: Database, store: ArtifactStore, directory: Path, config: dict[str, Any]) -> None:
    """Train the RM that chooses pairs after the warm-up: every decisive label so far, the
    iteration's ``rm`` config (``ensemble_size`` included). A saved one (its card is written last)
    is kept, so a job sent again does not train it twice; a cut run resumes from its checkpoints."""
    from worker.training.rm.config import RMTrainConfig
    from worker.training.rm.export import CARD_NAME, train_and_save

    if (directory / CARD_NAME).exists():
        return
    values = dict(config.get("rm") or {})
    ensemble_size = int(values.pop("ensemble_size", 1))
    labels = labelled_pairs(db, store)
    if not any(label.choice != "not_sure" for label in labels):
        raise ValueError("the warm-up batch has no decisive label: no RM to choose the other pairs with")
    train_and_save(labels, directory, RMTrainConfig.from_dict(values), ensemble_size=ensemble_size)
