"""Reward-model rows <-> labels in the database and the RM trainer (docs/reward_model.md).

Each run trains on all decisive labels so far (train batches; gold pairs measure labelers and are
left out, repeats are kept: they are real answers), warm-started from the parent RM. Each label
carries its labeler's user id, which the labeler models of the loss (``rm.labeler_model``) learn a
parameter for; their estimates are recorded in the row's ``metrics["labeler_model"]``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from server.artifacts import ArtifactStore
from server.db.models import BatchPurpose, RewardModel, RewardModelStatus
from server.db.session import Database
from server.repositories import labels as labels_repo
from server.repositories import trajectories as trajectories_repo
from worker.training.rm.windows import LabelledPair
from worker.training.rm.windows import Trajectory as RMTrajectory


def rm_trajectory(store: ArtifactStore, npz_path: str, trajectory_id: int) -> RMTrajectory:
    """A stored trajectory's ``joint_pos`` and ``actions`` as the RM sees them (keyed by its id)."""
    with np.load(store.path(npz_path), allow_pickle=False) as arrays:
        return RMTrajectory(
            arrays["joint_pos"].astype(np.float32), arrays["actions"].astype(np.float32), key=trajectory_id
        )


def labelled_pairs(
    db: Database, store: ArtifactStore, purposes: tuple[BatchPurpose, ...] = (BatchPurpose.train,)
) -> list[LabelledPair]:
    """Every label on pairs of the given batch purposes, resolved to 'a' / 'b' / 'not_sure' by the
    preferred trajectory (the side it was shown on never reaches the trainer), with its labeler's
    user id."""
    with db.session() as session:
        rows = labels_repo.training_rows(session, purposes)
        needed = {t for row in rows for t in (row[2], row[3])}
        paths = {tid: row.npz_path for tid, row in trajectories_repo.by_ids(session, list(needed)).items()}
    cache: dict[int, RMTrajectory] = {}

    def trajectory(tid: int) -> RMTrajectory:
        if tid not in cache:
            cache[tid] = rm_trajectory(store, paths[tid], tid)
        return cache[tid]

    out = []
    for pair_id, repeat_of, a, b, preferred, labeler_id in rows:
        choice = "not_sure" if preferred is None else ("a" if preferred == a else "b")
        # A repeat shares its original's id so that both land on the same side of the split.
        out.append(LabelledPair(repeat_of or pair_id, trajectory(a), trajectory(b), choice, labeler_id))
    return out


def train_reward_model_row(
    db: Database,
    store: ArtifactStore,
    reward_model_id: int,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, object]:
    """Train the row's RM (config from the row), save it under ``reward_models/<id>``, record it."""
    from worker.training.rm.config import RMTrainConfig
    from worker.training.rm.export import train_and_save

    with db.session() as session:
        row = session.get(RewardModel, reward_model_id)
        if row is None:
            raise ValueError(f"reward model {reward_model_id} does not exist")
        if row.status == RewardModelStatus.ready and row.path and store.path(row.path).is_dir():
            return dict(row.metrics)
        config_values = dict(row.config)
        parent = session.get(RewardModel, row.parent_id) if row.parent_id else None
        parent_dir = store.path(parent.path) if parent is not None and parent.path else None
        row.status = RewardModelStatus.training
        session.commit()
    ensemble_size = int(config_values.pop("ensemble_size", 1))
    labels = labelled_pairs(db, store)
    if not any(label.choice != "not_sure" for label in labels):
        raise ValueError("no decisive labels to train on yet")
    relative = f"reward_models/{reward_model_id}"
    trained = train_and_save(
        labels,
        store.path(relative),
        RMTrainConfig.from_dict(config_values),
        parent_dir=parent_dir,
        parent_id=str(parent.id) if parent is not None else None,
        ensemble_size=ensemble_size,
        progress=progress,
    )
    with db.session() as session:
        row = session.get(RewardModel, reward_model_id)
        assert row is not None
        row.path = relative
        row.status = RewardModelStatus.ready
        estimates = {} if trained.labeler_estimates is None else {"labeler_model": trained.labeler_estimates}
        row.metrics = {**trained.metrics, "data": trained.data_summary, **estimates}
        session.commit()
        return dict(row.metrics)
