"""A first iteration with a scored pair selection: a uniform warm-up batch, then the batch an RM of
its labels chooses. The orchestrator and the job on real npz files and a real RM, no broker."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.models import Batch, Iteration, Job, JobStatus, Pair, Trajectory
from server.services.iterations import detail, train_label_progress
from tests.worker.fake_worker import label_all
from tests.worker.test_pair_selection import CONFIG, Outbox, _labeling_child, _rm_trajectory
from worker.orchestrator import advance_iteration
from worker.pair_selection import select_train_pairs, warmup_rm_path
from worker.training.rm.ensemble import RewardEnsemble, disagreement
from worker.training.rm.export import load_reward_model

WARMUP_CONFIG = CONFIG | {"rm": {"max_steps": 20, "eval_every": 10, "batch_size": 64, "ensemble_size": 2}}


def _pairs(db, batch_id: int) -> list[Pair]:
    with db.session() as session:
        return list(session.scalars(select(Pair).where(Pair.batch_id == batch_id).order_by(Pair.id)))


def _train_batches(db, iteration_id: int) -> list[Batch]:
    with db.session() as session:
        return list(
            session.scalars(select(Batch).where(Batch.iteration_id == iteration_id).order_by(Batch.id))
        )


def _succeed(db, job_id: int) -> None:
    with db.session() as session:
        session.get(Job, job_id).status = JobStatus.succeeded
        session.commit()


def _progress(db, iteration_id: int) -> tuple[int, int]:
    with db.session() as session:
        return train_label_progress(session, session.get(Iteration, iteration_id))


def test_a_first_iteration_labels_a_uniform_warm_up_then_the_pairs_its_rm_disagrees_on(
    db, settings, make_user
):
    store = ArtifactStore(settings.artifacts_dir)
    first, _ = _labeling_child(db, store, WARMUP_CONFIG, members=None)
    send = Outbox()
    assert advance_iteration(db, first, send) == "labeling"
    assert send == []  # the warm-up is drawn here, with no job
    (warmup,) = _train_batches(db, first)
    warmup_pairs = _pairs(db, warmup.id)
    assert warmup.pair_selection == "uniform" and len(warmup_pairs) == 3  # round(0.25 * 12)
    assert all(p.selection_score is None and p.labels_wanted == 2 for p in warmup_pairs)
    assert _progress(db, first) == (0, 24)  # the plan, 12 pairs x 2 labels, not the warm-up's 6
    with pytest.raises(ValueError, match="warm-up"):  # nothing to choose with before the labels
        select_train_pairs(db, store, first)

    assert advance_iteration(db, first, send) == "labeling" and send == []  # waits for its labels
    label_all(db, warmup.id, make_user().id)
    assert _progress(db, first) == (6, 24)
    assert advance_iteration(db, first, send) == "labeling"
    assert [name for name, _ in send] == ["rm.select_pairs"] and send[0][1][0] == first
    job_id = send[0][1][1]
    send.clear()

    result = select_train_pairs(db, store, first)
    ensemble = load_reward_model(store.path(warmup_rm_path(first)))
    assert isinstance(ensemble, RewardEnsemble) and len(ensemble.members) == 2
    assert select_train_pairs(db, store, first)["batch_id"] == result["batch_id"]  # made once
    assert result["candidates"] == 3 * 4 * 8 / 2 - 3  # every cross-policy pair but the warm-up's
    _, chosen = _train_batches(db, first)
    chosen_pairs = _pairs(db, chosen.id)
    assert chosen.pair_selection == "disagreement" and chosen.uniform_share == 0.0
    assert len(chosen_pairs) == 9 and not any(p.selected_uniformly for p in chosen_pairs)
    seen = [frozenset((p.trajectory_a_id, p.trajectory_b_id)) for p in warmup_pairs + chosen_pairs]
    assert len(set(seen)) == 12  # distinct, and none asked twice
    with db.session() as session:
        owner = {t.id: t for t in session.scalars(select(Trajectory))}
    for pair in chosen_pairs:
        a, b = owner[pair.trajectory_a_id], owner[pair.trajectory_b_id]
        assert a.task == b.task == pair.task and a.policy_id != b.policy_id
        assert pair.labels_wanted == pair.labels_missing == 2

    # The chosen pairs are the warm-up RM's top disagreements among the candidates left.
    clips = {tid: _rm_trajectory(store, row) for tid, row in owner.items()}
    taken = set(seen[:3])
    left = [
        (a, b)
        for a in owner
        for b in owner
        if a < b and owner[a].policy_id != owner[b].policy_id and frozenset((a, b)) not in taken
    ]
    scores = disagreement(ensemble, [(clips[a], clips[b]) for a, b in left])
    expected = dict(zip(left, scores, strict=True))
    for pair in chosen_pairs:
        assert pair.selection_score == pytest.approx(
            expected[(pair.trajectory_a_id, pair.trajectory_b_id)], abs=1e-6
        )
    assert sorted((p.selection_score for p in chosen_pairs), reverse=True) == pytest.approx(
        sorted(scores, reverse=True)[:9], abs=1e-6
    )

    with db.session() as session:
        shown = detail(session, first)
    assert (shown.batch_id, shown.train_batch_ids) == (warmup.id, [warmup.id, chosen.id])

    _succeed(db, job_id)
    assert advance_iteration(db, first, send) == "labeling" and send == []  # the chosen pairs' labels
    assert _progress(db, first) == (6, 24)
    label_all(db, chosen.id, make_user().id)
    assert advance_iteration(db, first, send) == "training_rm"
    assert [name for name, _ in send] == ["rm.train"]


def test_a_warm_up_that_leaves_no_candidate_fails_the_job_with_the_reason(db, settings, make_user):
    store = ArtifactStore(settings.artifacts_dir)
    # 3 policies x 4 rollouts give 48 cross-policy pairs; a warm-up of 48 of 60 leaves none.
    config = WARMUP_CONFIG | {"pairs_per_batch": 60, "uniform_share": 0.8, "pair_selection": "entropy"}
    first, _ = _labeling_child(db, store, config, members=None)
    send = Outbox()
    advance_iteration(db, first, send)
    (warmup,) = _train_batches(db, first)
    assert len(_pairs(db, warmup.id)) == 48
    label_all(db, warmup.id, make_user().id)
    with pytest.raises(ValueError, match="is left after the 48 warm-up pairs"):
        select_train_pairs(db, store, first)
