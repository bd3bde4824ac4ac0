"""A train batch chosen by the parent RM ensemble: the orchestrator's job, real npz files and a
real saved ensemble, no broker."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pandas as pd
import pytest
import torch
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.models import (
    Batch,
    Checkpoint,
    Iteration,
    Job,
    JobStatus,
    Pair,
    Policy,
    RewardModel,
    Trajectory,
)
from tests.worker.test_orchestrator import CONFIG as ORCHESTRATOR_CONFIG
from tests.worker.test_orchestrator import Outbox
from worker.orchestrator import advance_iteration
from worker.pair_selection import select_train_pairs
from worker.training.rm.ensemble import RewardEnsemble, disagreement
from worker.training.rm.export import load_reward_model, save_reward_model
from worker.training.rm.model import RewardModel as RMNet
from worker.training.rm.synthetic import smooth_trajectory

CONFIG = ORCHESTRATOR_CONFIG | {
    "tasks": ["HandOver"],
    "seeds_per_task": 3,
    "rollouts_per_checkpoint": 4,
    "pairs_per_batch": 12,
    "labels_per_pair": 2,
    "pair_selection": "disagreement",
    "uniform_share": 0.25,
}


def _npz(trajectory) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, joint_pos=trajectory.joint_pos, actions=trajectory.actions)
    return buffer.getvalue()


def _labeling_child(db, store: ArtifactStore, config: dict, members: int | None) -> tuple[int, list[int]]:
    """A done parent with a ready RM of ``members`` networks (1: a single RM; None: no parent at
    all), and its child at the labeling phase with 3 policies x 4 rollouts on disk; returns the
    child id and trajectory ids."""
    rng = np.random.default_rng(0)
    with db.session() as session:
        parent_id = None
        if members is not None:
            torch.manual_seed(0)
            nets = [RMNet().eval() for _ in range(members)]
            model = RewardEnsemble(nets) if members > 1 else nets[0]
            save_reward_model(model, store.path("reward_models/parent"))
            parent = Iteration(index=1, status="done", phase="done", config=dict(config))
            session.add(parent)
            session.flush()
            session.add(RewardModel(iteration_id=parent.id, status="ready", path="reward_models/parent"))
            parent_id = parent.id
        child = Iteration(
            index=2 if parent_id else 1,
            parent_id=parent_id,
            status="running",
            phase="labeling",
            config=dict(config),
        )
        session.add(child)
        session.flush()
        selected, ids = {}, []
        for seed in range(3):
            policy = Policy(iteration_id=child.id, task="HandOver", seed=seed, config={})
            session.add(policy)
            session.flush()
            checkpoint = Checkpoint(policy_id=policy.id, step=4, path=f"policies/{policy.id}/step_4")
            session.add(checkpoint)
            session.flush()
            selected[str(policy.id)] = {"checkpoint_id": checkpoint.id, "step": 4, "kept": True}
            for rollout in range(4):
                path = f"trajectories/checkpoint-{checkpoint.id}/{rollout}.npz"
                target = store.path(path)
                target.parent.mkdir(parents=True, exist_ok=True)
                clip = smooth_trajectory(rng, 30, n_hands=2, noise=float(rng.uniform(0.0, 0.4)))
                target.write_bytes(_npz(clip))
                row = Trajectory(
                    task="HandOver", policy_id=policy.id, checkpoint_id=checkpoint.id, seed=rollout,
                    length=30, n_hands=2, npz_path=path,
                )  # fmt: skip
                session.add(row)
                session.flush()
                ids.append(row.id)
        child.config = {**child.config, "selected_checkpoints": selected}
        session.commit()
        return child.id, ids


def test_disagreement_selection_makes_the_batch_in_a_job_with_the_ensembles_top_pairs(
    db, settings, client, admin
):
    store = ArtifactStore(settings.artifacts_dir)
    child_id, _ = _labeling_child(db, store, CONFIG, members=3)
    send = Outbox()
    assert advance_iteration(db, child_id, send) == "labeling"
    assert [name for name, _ in send] == ["rm.select_pairs"] and send[0][1][0] == child_id
    with db.session() as session:
        assert session.scalars(select(Batch).where(Batch.iteration_id == child_id)).first() is None

    result = select_train_pairs(db, store, child_id)
    assert select_train_pairs(db, store, child_id)["batch_id"] == result["batch_id"]  # made once
    with db.session() as session:
        job = session.get(Job, send[0][1][1])
        job.status = JobStatus.succeeded
        session.commit()
    send.clear()
    assert advance_iteration(db, child_id, send) == "labeling" and send == []  # waits for labels

    with db.session() as session:
        batch = session.scalars(select(Batch).where(Batch.iteration_id == child_id)).one()
        pairs = session.scalars(select(Pair).where(Pair.batch_id == batch.id).order_by(Pair.id)).all()
        owner = {t.id: t for t in session.scalars(select(Trajectory))}
    assert batch.pair_selection == "disagreement" and batch.uniform_share == 0.25
    assert len(pairs) == 12 and result["candidates"] == 3 * 4 * 8 / 2  # 12 clips, pairs across policies
    assert len({frozenset((p.trajectory_a_id, p.trajectory_b_id)) for p in pairs}) == 12  # distinct
    for pair in pairs:
        a, b = owner[pair.trajectory_a_id], owner[pair.trajectory_b_id]
        assert a.task == b.task == pair.task and a.policy_id != b.policy_id
        assert pair.labels_wanted == pair.labels_missing == 2
    assert sum(p.selected_uniformly for p in pairs) == 3  # round(0.25 * 12)

    # The stored scores are the ensemble's disagreement, and the selected pairs are its top ones.
    ensemble = load_reward_model(store.path("reward_models/parent"))
    clips = {t.id: _rm_trajectory(store, t) for t in owner.values()}
    candidates = [(a, b) for a in owner for b in owner if a < b and owner[a].policy_id != owner[b].policy_id]
    expected = dict(
        zip(candidates, disagreement(ensemble, [(clips[a], clips[b]) for a, b in candidates]), strict=True)
    )
    for pair in pairs:
        assert pair.selection_score == pytest.approx(
            expected[(pair.trajectory_a_id, pair.trajectory_b_id)], abs=1e-6
        )
    # The export carries the strategy and every pair's score.
    response = client.get(
        f"/api/v1/exports/preferences?batch={batch.id}&format=parquet", headers=admin.headers
    )
    assert response.status_code == 200, response.text
    exported = pd.read_parquet(
        io.BytesIO(zipfile.ZipFile(io.BytesIO(response.content)).read("pairs.parquet"))
    )
    assert exported["pair_id"].tolist() == [p.id for p in pairs]
    assert set(exported["pair_selection"]) == {"disagreement"}
    assert exported["selection_score"].tolist() == [p.selection_score for p in pairs]
    assert exported["selected_uniformly"].tolist() == [p.selected_uniformly for p in pairs]

    drawn = {(p.trajectory_a_id, p.trajectory_b_id) for p in pairs if p.selected_uniformly}
    left = sorted((v for k, v in expected.items() if k not in drawn), reverse=True)
    assert sorted(
        (p.selection_score for p in pairs if not p.selected_uniformly), reverse=True
    ) == pytest.approx(left[:9], abs=1e-6)


def _rm_trajectory(store, row):
    from worker.reward_models import rm_trajectory

    return rm_trajectory(store, row.npz_path, row.id)


def test_disagreement_over_a_single_rm_is_refused_and_entropy_works_with_one(db, settings):
    store = ArtifactStore(settings.artifacts_dir)
    child_id, _ = _labeling_child(db, store, CONFIG, members=1)
    with pytest.raises(ValueError, match="ensemble"):
        select_train_pairs(db, store, child_id)
    with db.session() as session:
        child = session.get(Iteration, child_id)
        child.config = {**child.config, "pair_selection": "entropy", "uniform_share": 0.0}
        session.commit()
    result = select_train_pairs(db, store, child_id)
    with db.session() as session:
        batch = session.get(Batch, result["batch_id"])
        scores = [p.selection_score for p in session.scalars(select(Pair).where(Pair.batch_id == batch.id))]
    assert batch.pair_selection == "entropy" and len(scores) == 12
    assert all(0.0 <= s <= 1.0 for s in scores)
