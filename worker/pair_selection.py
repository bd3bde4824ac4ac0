"""A train batch chosen by the parent RM: the candidates of :func:`worker.pair_candidates.candidate_pairs`
scored by :mod:`worker.training.rm.selection` (``disagreement`` or ``entropy``), the top-scored
ones kept beside a uniformly drawn share, and every pair's score stored with the batch."""

from __future__ import annotations

from server.artifacts import ArtifactStore
from server.db.models import BatchPurpose
from server.db.session import Database, begin_write
from server.repositories import batches as batches_repo
from server.repositories import iterations as repo
from worker.pair_candidates import candidate_pairs, scored_selection, train_candidate_rows
from worker.reward_models import rm_trajectory


def select_train_pairs(db: Database, store: ArtifactStore, iteration_id: int) -> dict[str, object]:
    """Make the iteration's train batch by its ``pair_selection`` (once: an existing batch is
    returned as it is); raises ValueError when the iteration has no scored selection to make."""
    from worker.training.rm.ensemble import RewardEnsemble
    from worker.training.rm.export import load_reward_model
    from worker.training.rm.selection import candidate_probabilities, choose, selection_scores

    with db.session() as session:
        iteration = repo.by_id(session, iteration_id)
        if iteration is None:
            raise ValueError(f"iteration {iteration_id} does not exist")
        existing = repo.train_batch_of(session, iteration_id)
        if existing is not None:
            return {"batch_id": existing.id, "pairs": existing.size}
        parent_rm = scored_selection(session, iteration)
        if parent_rm is None or not parent_rm.path:
            raise ValueError(
                f"iteration {iteration_id} chooses its pairs uniformly or has no ready parent RM"
            )
        config = dict(iteration.config)
        rows, previous = train_candidate_rows(session, iteration)
        ids = sorted({row[0] for row in rows} | {row[0] for row in previous})
        paths = {t.id: t.npz_path for t in repo.trajectories_by_ids(session, ids)}
        rm_dir, rm_id = store.path(parent_rm.path), parent_rm.id
    strategy = str(config["pair_selection"])
    uniform_share = float(config.get("uniform_share", 0.25))
    tasks = list(config["tasks"])
    candidates = [
        (task, a, b) for task, pairs in candidate_pairs(rows, tasks, previous).items() for a, b in pairs
    ]
    if not candidates:
        raise ValueError("no pair of trajectories of the same task and different policies")
    model = load_reward_model(rm_dir)
    if strategy == "disagreement" and not isinstance(model, RewardEnsemble):
        raise ValueError(
            f"pair_selection disagreement needs the parent's RM {rm_id} to be an ensemble "
            "(rm.ensemble_size >= 2); a single RM agrees with itself on every pair"
        )
    position = {tid: i for i, tid in enumerate(ids)}
    trajectories = [rm_trajectory(store, paths[tid], tid) for tid in ids]
    probabilities = candidate_probabilities(
        model, trajectories, [(position[a], position[b]) for _, a, b in candidates]
    )
    scores = selection_scores(probabilities, strategy)  # type: ignore[arg-type]
    picked = choose(
        [task for task, _, _ in candidates],
        scores,
        int(config["pairs_per_batch"]),
        uniform_share,
        iteration_id,
    )
    with db.session() as session:
        begin_write(session)
        existing = repo.train_batch_of(session, iteration_id)
        if existing is not None:  # a concurrent copy of this job made it first
            return {"batch_id": existing.id, "pairs": existing.size}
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
            "reward_model_id": rm_id,
        }
