"""Evaluation and the iteration report: POST .../evaluate and GET /api/v1/reports/{id} (no worker).

``build_loop`` writes the rows two iterations leave behind (originals, then their rm_finetuned
children with parent links, checkpoints with success rates, ``selected_checkpoints``, trajectories
with ready videos and real ``.npz`` files); tests/worker/test_evaluation.py reuses it.
"""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass, field
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import (
    Batch,
    BatchPurpose,
    Checkpoint,
    Iteration,
    Job,
    JobStatus,
    Label,
    Pair,
    Policy,
    PolicyKind,
    RewardModel,
    Trajectory,
    VideoStatus,
)
from server.repositories import batches as batches_repo

TASKS = ["HandOver", "CatchUnderarm"]
ROLLOUTS = 3
SUCCESS = {
    PolicyKind.original: {("HandOver", 0): 0.6, ("HandOver", 1): 0.8, ("CatchUnderarm", 0): 0.2, ("CatchUnderarm", 1): 0.4},
    PolicyKind.rm_finetuned: {("HandOver", 0): 0.5, ("HandOver", 1): 0.9, ("CatchUnderarm", 0): 0.1, ("CatchUnderarm", 1): None},
}  # fmt: skip
NOT_READY = {("HandOver", 1, 1)}
"""(task, seed, rollout) of the fine-tuned iteration whose video is still pending."""
RM_METRICS = {
    "val_pair_accuracy": 0.75, "val_loss": 0.61, "steps": 40,
    "data": {"labels": 12, "pairs": 10, "windows": 480},
}  # fmt: skip


@dataclass
class Loop:
    it1: int
    it2: int
    rm1: int
    rm2: int
    originals: dict[tuple[str, int], int] = field(default_factory=dict)
    finetuned: dict[tuple[str, int], int] = field(default_factory=dict)
    rollouts: dict[int, list[int]] = field(default_factory=dict)
    """Policy id -> its selected checkpoint's trajectory ids, in rollout order."""
    stale: dict[int, int] = field(default_factory=dict)
    """Policy id -> a trajectory of its unselected checkpoint."""
    train1: int = 0
    train2: int = 0


def _npz(store: ArtifactStore, relative: str, length: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    path = store.path(relative)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        joint_pos=rng.uniform(-1, 1, (length, 2, 24)).astype(np.float32),
        actions=rng.uniform(-1, 1, (length, 2, 20)).astype(np.float32),
    )


def add_iteration(
    session, store, loop: Loop, *, index, parent_id, kind, parents, status="done", phase="done"
):
    """One iteration's policies (two seeds per task), checkpoints and trajectories."""
    config = {"tasks": TASKS, "seeds_per_task": 2, "labels_per_pair": 2, "pairs_per_batch": 4}
    iteration = Iteration(index=index, parent_id=parent_id, status=status, phase=phase, config=config)
    session.add(iteration)
    session.flush()
    selected = {}
    out = {}
    for task in TASKS:
        for seed in (0, 1):
            policy = Policy(
                iteration_id=iteration.id,
                task=task,
                seed=seed,
                kind=kind,
                parent_id=parents.get((task, seed)),
                name=f"{task}-it{index}-s{seed}",
                config={"reward_model_id": loop.rm1} if kind == PolicyKind.rm_finetuned else {},
            )
            session.add(policy)
            session.flush()
            old = Checkpoint(
                policy_id=policy.id, step=2, path=f"p/{policy.id}/2", success_rate=0.0, kept=False
            )
            chosen = Checkpoint(
                policy_id=policy.id,
                step=4,
                path=f"p/{policy.id}/4",
                success_rate=SUCCESS.get(kind, {}).get((task, seed)),
                kept=True,
            )
            session.add_all([old, chosen])
            session.flush()
            selected[str(policy.id)] = {"checkpoint_id": chosen.id, "step": 4, "kept": True}
            ids = []
            for k, checkpoint in [*((k, chosen) for k in range(ROLLOUTS)), (0, old)]:
                relative = f"trajectories/checkpoint-{checkpoint.id}/rollout{k}.npz"
                length = 10 + 3 * k + seed
                _npz(store, relative, length, seed=checkpoint.id * 10 + k)
                ready = (task, seed, k) not in NOT_READY or kind == PolicyKind.original
                trajectory = Trajectory(
                    task=task, policy_id=policy.id, checkpoint_id=checkpoint.id, seed=k, length=length,
                    n_hands=2, npz_path=relative, video_path=f"videos/{checkpoint.id}-{k}.mp4",
                    video_status=VideoStatus.ready if ready else VideoStatus.pending,
                )  # fmt: skip
                session.add(trajectory)
                session.flush()
                ids.append(trajectory.id)
            loop.rollouts[policy.id] = ids[:ROLLOUTS]
            loop.stale[policy.id] = ids[ROLLOUTS]
            out[(task, seed)] = policy.id
    iteration.config = {**config, "selected_checkpoints": selected}
    return iteration.id, out


def build_loop(db, settings, *, phase="done") -> Loop:
    """Iteration 1 (originals, its RM ready) and iteration 2 (rm_finetuned children, fine-tuned
    with RM 1; its own RM ready), each with a train batch. Iteration 1's train batch has HandOver
    pairs only: HandOver is seen, CatchUnderarm unseen."""
    store = ArtifactStore(settings.artifacts_dir)
    loop = Loop(0, 0, 0, 0)
    with db.session() as session:
        loop.it1, loop.originals = add_iteration(
            session, store, loop, index=1, parent_id=None, kind=PolicyKind.original, parents={}
        )
        rm1 = RewardModel(iteration_id=loop.it1, status="ready", path="reward_models/1", metrics=RM_METRICS)
        session.add(rm1)
        session.flush()
        loop.rm1 = rm1.id
        loop.it2, loop.finetuned = add_iteration(
            session, store, loop, index=2, parent_id=loop.it1, kind=PolicyKind.rm_finetuned,
            parents=loop.originals, phase=phase, status="done" if phase == "done" else "running",
        )  # fmt: skip
        rm2 = RewardModel(
            iteration_id=loop.it2,
            parent_id=rm1.id,
            status="ready",
            path="reward_models/2",
            metrics=RM_METRICS,
        )
        session.add(rm2)
        session.flush()
        loop.rm2 = rm2.id
        o0, o1 = (loop.rollouts[loop.originals[("HandOver", s)]] for s in (0, 1))
        train1 = batches_repo.add_with_pairs(
            session, BatchPurpose.train, 1,
            [("HandOver", o0[0], o1[0], None), ("HandOver", o0[1], o1[1], None),
             ("HandOver", o1[2], o0[2], None), ("HandOver", o0[0], o1[1], None)],
            None, loop.it1,
        )  # fmt: skip
        f0, f1 = (loop.rollouts[loop.finetuned[("HandOver", s)]] for s in (0, 1))
        train2 = batches_repo.add_with_pairs(
            session, BatchPurpose.train, 1, [("HandOver", f0[1], f1[0], None)], None, loop.it2
        )
        loop.train1, loop.train2 = train1.id, train2.id
        session.commit()
    return loop


def pairs_of(db, batch_id) -> list[tuple[str, int, int]]:
    with db.session() as session:
        rows = session.scalars(select(Pair).where(Pair.batch_id == batch_id).order_by(Pair.id))
        return [(p.task, p.trajectory_a_id, p.trajectory_b_id) for p in rows]


def add_label(db, labeler_id, batch_id, a, b, preferred, *, shown_left, repeat_of=None, gold=None):
    """A label on the pair (a, b) of the batch; ``preferred`` a trajectory id or None (Not Sure),
    ``shown_left`` the trajectory that was on the left, so the choice follows from the two."""
    with db.session() as session:
        pair = session.scalars(
            select(Pair).where(
                Pair.batch_id == batch_id, Pair.trajectory_a_id == a, Pair.trajectory_b_id == b,
                Pair.repeat_of_id.is_(None), Pair.gold_preferred_id.is_(None),
            )
        ).first()  # fmt: skip
        if repeat_of is not None or gold is not None or pair is None:
            pair = Pair(
                batch_id=batch_id, task="HandOver" if pair is None else pair.task, trajectory_a_id=a,
                trajectory_b_id=b, labels_wanted=1, labels_missing=1, repeat_of_id=repeat_of,
                repeat_for_id=labeler_id if repeat_of else None, gold_preferred_id=gold,
            )  # fmt: skip
            session.add(pair)
            session.flush()
        choice = "not_sure" if preferred is None else ("left" if preferred == shown_left else "right")
        session.add(
            Label(
                pair_id=pair.id, labeler_id=labeler_id, choice=choice, left_trajectory_id=shown_left,
                preferred_trajectory_id=preferred, client_token=uuid.uuid4().hex,
            )
        )  # fmt: skip
        pair.labels_missing -= 1
        session.commit()
        return pair.id


@pytest.fixture
def sent(monkeypatch):
    """Celery messages the API sends after commit, by task name."""
    messages: list[tuple[str, tuple]] = []
    monkeypatch.setattr("server.jobs.send_now", lambda _settings, name, *args: messages.append((name, args)))
    return messages


def _evaluate(client, admin, iteration_id, body=None):
    return client.post(f"/api/v1/iterations/{iteration_id}/evaluate", headers=admin.headers, json=body)


# --- POST /api/v1/iterations/{id}/evaluate --------------------------------------------------------


def test_evaluate_pairs_each_finetuned_policy_with_its_own_ancestor_rollout_by_rollout(
    client, admin, db, settings, sent
):
    loop = build_loop(db, settings)
    response = _evaluate(client, admin, loop.it2)
    assert response.status_code == 202, response.text
    body = response.json()
    # 2 tasks x 2 seeds x 3 rollouts, less the fine-tuned rollout whose video is not ready
    assert body["size"] == 11 and body["iteration_id"] == loop.it2
    expected = []
    for task in TASKS:
        for k in range(ROLLOUTS):
            for seed in (0, 1):
                if (task, seed, k) in NOT_READY:
                    continue  # skipped, not shifted: rollout 2 still meets rollout 2
                mine = loop.rollouts[loop.finetuned[(task, seed)]][k]
                theirs = loop.rollouts[loop.originals[(task, seed)]][k]
                expected.append((task, mine, theirs))
    assert pairs_of(db, body["batch_id"]) == expected
    with db.session() as session:
        batch = session.get(Batch, body["batch_id"])
        assert batch.purpose == BatchPurpose.eval and batch.iteration_id == loop.it2
        assert batch.labels_per_pair == 2 and batch.created_by_id == admin.id  # the iteration's default
        job = session.get(Job, body["job_id"])
        assert (job.kind, job.target_id, job.iteration_id, job.status) == (
            "iteration.evaluate", loop.it2, loop.it2, JobStatus.queued,
        )  # fmt: skip
    assert sent == [("iteration.evaluate", (loop.it2, body["job_id"]))]


def test_evaluate_is_idempotent_and_sends_a_failed_job_again(client, admin, db, settings, sent):
    loop = build_loop(db, settings)
    first = _evaluate(client, admin, loop.it2).json()
    again = _evaluate(client, admin, loop.it2, {"pairs_per_task": 1})
    assert again.status_code == 202 and again.json() == first
    assert len(sent) == 1  # the job is still queued: nothing sent twice
    with db.session() as session:
        evals = session.scalars(select(Batch.id).where(Batch.purpose == BatchPurpose.eval)).all()
        assert evals == [first["batch_id"]]
        job = session.get(Job, first["job_id"])
        job.status, job.attempts, job.error = JobStatus.failed, 1, "ValueError: broke\ntraceback"
        session.commit()
    third = _evaluate(client, admin, loop.it2)
    assert third.json() == first and sent[-1] == ("iteration.evaluate", (loop.it2, first["job_id"]))
    with db.session() as session:
        job = session.get(Job, first["job_id"])
        assert job.status == JobStatus.queued and "ValueError: broke" in job.message
        job.status, job.attempts, job.error = JobStatus.running, 2, None
        job.heartbeat_at = utcnow() - timedelta(seconds=settings.stale_job_seconds + 5)
        session.commit()
    assert _evaluate(client, admin, loop.it2).json() == first and len(sent) == 3  # its worker was lost
    with db.session() as session:
        job = session.get(Job, first["job_id"])
        assert job.status == JobStatus.queued and "last heartbeat" in job.message
        job.status, job.heartbeat_at = JobStatus.running, utcnow()
        session.commit()
    assert _evaluate(client, admin, loop.it2).json() == first and len(sent) == 3  # alive: left alone


def test_pairs_per_task_caps_each_task_spread_over_seeds(client, admin, db, settings, sent):
    loop = build_loop(db, settings)
    body = _evaluate(client, admin, loop.it2, {"pairs_per_task": 4, "labels_per_pair": 3}).json()
    pairs = pairs_of(db, body["batch_id"])
    assert body["size"] == 8 and [t for t, _, _ in pairs] == ["HandOver"] * 4 + ["CatchUnderarm"] * 4
    rollout = {
        t: (s, k) for (task, s), pid in loop.finetuned.items() for k, t in enumerate(loop.rollouts[pid])
    }
    # (seed, rollout): rollout 0 of both seeds first; seed 1's rollout 1 has no ready video
    assert [rollout[a] for _, a, _ in pairs[:4]] == [(0, 0), (1, 0), (0, 1), (0, 2)]
    assert [rollout[a] for _, a, _ in pairs[4:]] == [(0, 0), (1, 0), (0, 1), (1, 1)]
    with db.session() as session:
        assert session.get(Batch, body["batch_id"]).labels_per_pair == 3


def test_a_later_iteration_is_paired_with_the_root_originals(client, admin, db, settings, sent):
    loop = build_loop(db, settings)
    store = ArtifactStore(settings.artifacts_dir)
    with db.session() as session:
        it3, third = add_iteration(
            session, store, loop, index=3, parent_id=loop.it2, kind=PolicyKind.rm_finetuned,
            parents=loop.finetuned,
        )  # fmt: skip
        session.commit()
    pairs = pairs_of(db, _evaluate(client, admin, it3).json()["batch_id"])
    assert len(pairs) == 11
    originals = {t: pid for pid in loop.originals.values() for t in loop.rollouts[pid]}
    owner = {t: key for key, pid in loop.originals.items() for t in loop.rollouts[pid]}
    for task, mine, theirs in pairs:  # iteration 1's trajectories, of the same seed and rollout
        assert theirs in originals
        index = next(k for pid in third.values() for k, t in enumerate(loop.rollouts[pid]) if t == mine)
        seed = next(s for (tk, s), pid in third.items() if mine in loop.rollouts[pid])
        assert owner[theirs] == (task, seed) and loop.rollouts[originals[theirs]][index] == theirs


def test_evaluate_errors(client, admin, db, settings, make_user, sent):
    loop = build_loop(db, settings, phase="rendering")
    assert _evaluate(client, admin, 999).status_code == 404
    first = _evaluate(client, admin, loop.it1)
    assert first.status_code == 409
    assert (
        "trained originals only; evaluate an iteration that fine-tuned with an RM" in first.json()["detail"]
    )
    early = _evaluate(client, admin, loop.it2)
    assert early.status_code == 409 and "has not rendered its trajectories yet" in early.json()["detail"]
    for needle, body in {
        "unknown field(s) pairs; allowed: labels_per_pair, pairs_per_task": {"pairs": 3},
        "greater than or equal to 1": {"pairs_per_task": 0},
    }.items():
        response = _evaluate(client, admin, loop.it2, body)
        assert response.status_code == 422 and needle in response.text, response.text
    labeler = make_user("labeler")
    assert client.post(f"/api/v1/iterations/{loop.it2}/evaluate", headers=labeler.headers).status_code == 403
    assert client.post(f"/api/v1/iterations/{loop.it2}/evaluate").status_code == 401
    with db.session() as session:
        session.get(Iteration, loop.it2).status = "failed"
        session.commit()
    failed = _evaluate(client, admin, loop.it2)
    assert failed.status_code == 409 and "is failed" in failed.json()["detail"]
    with db.session() as session:
        it2 = session.get(Iteration, loop.it2)
        it2.status, it2.phase = "running", "labeling"
        session.commit()
    assert _evaluate(client, admin, loop.it2).status_code == 202  # labeling: every video rendered
    assert sent and all(name == "iteration.evaluate" for name, _ in sent)


# --- GET /api/v1/reports/{iteration_id} -----------------------------------------------------------


def label_the_loop(db, loop: Loop, eval_batch_id: int, labeler_id: int) -> None:
    """Hand-counted labels (see the expected numbers in the tests below)."""
    o = {key: loop.rollouts[pid] for key, pid in loop.originals.items()}
    f = {key: loop.rollouts[pid] for key, pid in loop.finetuned.items()}
    h0, h1, c0, c1 = ("HandOver", 0), ("HandOver", 1), ("CatchUnderarm", 0), ("CatchUnderarm", 1)
    # iteration 1's train batch: O(H,0) wins 2, loses 1, one Not Sure
    add_label(db, labeler_id, loop.train1, o[h0][0], o[h1][0], o[h0][0], shown_left=o[h1][0])
    add_label(db, labeler_id, loop.train1, o[h0][1], o[h1][1], o[h1][1], shown_left=o[h1][1])
    add_label(db, labeler_id, loop.train1, o[h1][2], o[h0][2], o[h0][2], shown_left=o[h1][2])
    add_label(db, labeler_id, loop.train1, o[h0][0], o[h1][1], None, shown_left=o[h0][0])
    # iteration 2's train batch: F(H,1) beats F(H,0)
    add_label(db, labeler_id, loop.train2, f[h0][1], f[h1][0], f[h1][0], shown_left=f[h0][1])
    # eval batch (a = fine-tuned, b = original)
    e1 = add_label(db, labeler_id, eval_batch_id, f[h0][0], o[h0][0], f[h0][0], shown_left=f[h0][0])
    # the fine-tuned trajectory shown on the right and chosen: "right" counts for Policy+RM
    add_label(db, labeler_id, eval_batch_id, f[h1][0], o[h1][0], f[h1][0], shown_left=o[h1][0])
    add_label(db, labeler_id, eval_batch_id, f[h0][1], o[h0][1], o[h0][1], shown_left=o[h0][1])
    add_label(db, labeler_id, eval_batch_id, f[h0][2], o[h0][2], None, shown_left=o[h0][2])
    add_label(db, labeler_id, eval_batch_id, f[c0][0], o[c0][0], o[c0][0], shown_left=f[c0][0])
    add_label(db, labeler_id, eval_batch_id, f[c1][0], o[c1][0], None, shown_left=f[c1][0])
    # excluded everywhere: a repeat (sides swapped) answered the other way, and a gold pair
    add_label(db, labeler_id, eval_batch_id, f[h0][0], o[h0][0], o[h0][0], shown_left=o[h0][0], repeat_of=e1)
    add_label(db, labeler_id, eval_batch_id, f[h0][0], o[h0][1], o[h0][1], shown_left=f[h0][0], gold=o[h0][1])


def _report(client, admin, iteration_id):
    response = client.get(f"/api/v1/reports/{iteration_id}", headers=admin.headers)
    assert response.status_code == 200, response.text
    return response.json()


def test_report_preference_success_and_consistency_against_hand_counts(
    client, admin, db, settings, make_user, sent
):
    loop = build_loop(db, settings)
    evaluated = _evaluate(client, admin, loop.it2).json()
    label_the_loop(db, loop, evaluated["batch_id"], make_user("labeler").id)
    report = _report(client, admin, loop.it2)
    assert set(report) == {
        "iteration", "reward_model", "labels", "evaluation", "preference", "success", "consistency",
        "consistency_sets", "diversity", "labelers",
    }  # fmt: skip
    assert report["iteration"] == {
        "id": loop.it2, "index": 2, "status": "done", "phase": "done", "parent_id": loop.it1, "tasks": TASKS
    }  # fmt: skip
    assert report["reward_model"] == {
        "id": loop.rm2, "status": "ready", "val_accuracy": 0.75, "val_loss": 0.61, "labels": 12, "pairs": 10,
        "windows": 480,
    }  # fmt: skip
    # eval: 11 pairs x 2 wanted + the gold pair's 1; 6 labels + the gold one (the repeat is not counted)
    assert report["labels"] == {"train": {"in": 1, "wanted": 1}, "eval": {"in": 7, "wanted": 23}}
    assert report["evaluation"] == {
        "batch_id": evaluated["batch_id"], "size": 11, "job_id": evaluated["job_id"], "job_status": "queued",
        "reward_model_id": None, "analysed": False,
    }  # fmt: skip

    preference = report["preference"]
    assert preference["reward_model_id"] == loop.rm1
    hand = {t["task"]: t for t in preference["tasks"]}
    assert hand["HandOver"] == {
        "task": "HandOver", "seen": True, "policy_rm": 0.5, "original": 0.25, "not_sure": 0.25, "labels": 4
    }  # fmt: skip
    assert hand["CatchUnderarm"] == {
        "task": "CatchUnderarm", "seen": False, "policy_rm": 0.0, "original": 0.5, "not_sure": 0.5, "labels": 2
    }  # fmt: skip
    assert preference["seen"] == {"policy_rm": 0.5, "original": 0.25, "not_sure": 0.25, "labels": 4}
    assert preference["unseen"] == {"policy_rm": 0.0, "original": 0.5, "not_sure": 0.5, "labels": 2}
    assert preference["total"] == pytest.approx(
        {"policy_rm": 2 / 6, "original": 2 / 6, "not_sure": 2 / 6, "labels": 6}
    )

    success = {row["task"]: row for row in report["success"]}
    assert success["HandOver"]["original"] == pytest.approx({"mean": 0.7, "std": 0.1, "seeds": 2})
    assert success["HandOver"]["finetuned"] == pytest.approx({"mean": 0.7, "std": 0.2, "seeds": 2})
    assert success["CatchUnderarm"]["original"] == pytest.approx({"mean": 0.3, "std": 0.1, "seeds": 2})
    assert success["CatchUnderarm"]["finetuned"] == {"mean": 0.1, "std": 0.0, "seeds": 1}  # one unmeasured

    c = {(row["task"], row["kind"], row["policy_id"]): row for row in report["consistency"]}
    assert len(c) == 8 and all(row["rm_score"] is None for row in report["consistency"])

    def policy(kind, task, seed):
        pid = (loop.originals if kind == "original" else loop.finetuned)[(task, seed)]
        row = c[(task, kind, pid)]
        assert row["iteration_id"] == (loop.it1 if kind == "original" else loop.it2)
        return row["c_hf"], row["comparisons"]

    # train +1 -1 +1 (Not Sure), eval -1 +1 (Not Sure)
    assert policy("original", "HandOver", 0) == pytest.approx((1 / 5, 5))
    assert policy("original", "HandOver", 1) == pytest.approx((-0.5, 4))  # train -1 +1 -1, eval -1
    assert policy("rm_finetuned", "HandOver", 0) == pytest.approx((-1 / 3, 3))  # eval +1 -1 (NS), train -1
    assert policy("rm_finetuned", "HandOver", 1) == (1.0, 2)  # eval +1, train +1
    assert policy("original", "CatchUnderarm", 0) == (1.0, 1)
    assert policy("rm_finetuned", "CatchUnderarm", 0) == (-1.0, 1)
    assert policy("original", "CatchUnderarm", 1) == (None, 0)  # only a Not Sure
    sets = {
        (row["task"], row["kind"]): (row["c_hf"], row["comparisons"]) for row in report["consistency_sets"]
    }
    assert sets[("HandOver", "original")] == pytest.approx((-1 / 3, 3))  # pairs inside the set do not count
    assert sets[("HandOver", "rm_finetuned")] == pytest.approx((1 / 3, 3))
    assert sets[("CatchUnderarm", "original")] == (1.0, 1)
    assert sets[("CatchUnderarm", "rm_finetuned")] == (-1.0, 1)
    assert report["diversity"] == []
    # Labeler quality over this iteration's batches: its train label and the eight eval-batch labels
    # (repeat and gold included), not iteration 1's four; the global report has all thirteen.
    (mine,) = report["labelers"]["labelers"]
    assert mine["labels"] == 9 and mine["repeats"] == 1 and mine["self_consistency"] == 0.0
    assert mine["gold_labels"] == 1 and mine["gold_accuracy"] == 1.0
    (everything,) = client.get("/api/v1/reports/labelers", headers=admin.headers).json()["labelers"]
    assert everything["labels"] == 13 and everything["username"] == mine["username"]


def test_report_after_the_analysis_has_rm_scores_and_diversity(client, admin, db, settings, sent):
    loop = build_loop(db, settings)
    evaluated = _evaluate(client, admin, loop.it2).json()
    scores = {str(pid): 0.1 * i for i, pid in enumerate([*loop.originals.values(), *loop.finetuned.values()])}
    diversity = [
        {"task": "HandOver", "kind": "original", "mean_pairwise_distance": 3.5, "rms_step_distance": 0.35,
         "pairs": 9, "align_length": 100, "policies": 2, "trajectories": 3,
         "tsne_path": f"reports/iteration-{loop.it2}/tsne-HandOver.png"},
    ]  # fmt: skip
    with db.session() as session:
        iteration = session.get(Iteration, loop.it2)
        iteration.results = {
            "evaluation": {
                "reward_model_id": loop.rm2, "trajectory_scores": {}, "policy_scores": scores,
                "diversity": diversity, "finished_at": "2026-01-01T00:00:00+00:00",
            }
        }  # fmt: skip
        session.get(Job, evaluated["job_id"]).status = JobStatus.succeeded
        session.commit()
    report = _report(client, admin, loop.it2)
    assert report["evaluation"]["analysed"] and report["evaluation"]["reward_model_id"] == loop.rm2
    assert report["evaluation"]["job_status"] == "succeeded"
    assert {str(row["policy_id"]): row["rm_score"] for row in report["consistency"]} == pytest.approx(scores)
    sets = {(row["task"], row["kind"]): row["rm_score"] for row in report["consistency_sets"]}
    hand = [scores[str(loop.originals[("HandOver", s)])] for s in (0, 1)]
    assert sets[("HandOver", "original")] == pytest.approx(sum(hand) / 2)
    keys = ("task", "kind", "mean_pairwise_distance", "policies", "trajectories", "tsne_path")
    assert report["diversity"] == [{key: diversity[0][key] for key in keys}]


def test_report_of_a_first_iteration_and_errors(client, admin, db, settings, make_user):
    loop = build_loop(db, settings)
    report = _report(client, admin, loop.it1)
    assert report["evaluation"] is None and report["labels"]["eval"] is None
    assert report["labels"]["train"] == {"in": 0, "wanted": 4}
    assert [row["finetuned"] for row in report["success"]] == [None, None]
    assert report["success"][0]["original"] == pytest.approx({"mean": 0.7, "std": 0.1, "seeds": 2})
    assert {row["kind"] for row in report["consistency"]} == {"original"} and len(report["consistency"]) == 4
    empty = {"policy_rm": None, "original": None, "not_sure": None, "labels": 0}
    assert report["preference"]["total"] == empty
    assert report["preference"]["seen"]["labels"] == 0 and report["preference"]["unseen"]["policy_rm"] is None
    assert client.get("/api/v1/reports/999", headers=admin.headers).status_code == 404
    assert client.get(f"/api/v1/reports/{loop.it1}", headers=make_user("labeler").headers).status_code == 403


# --- dexprefs report ID -----------------------------------------------------------------------------


def test_cli_report(db, settings, make_user, settings_env, sent):
    from dexprefs.cli import app
    from server.services.iterations import evaluate

    loop = build_loop(db, settings)
    with db.session() as session:
        batch_id = evaluate(session, settings, loop.it2).batch_id
    label_the_loop(db, loop, batch_id, make_user("labeler").id)
    runner = CliRunner()
    shown = runner.invoke(app, ["report", str(loop.it2)], terminal_width=200)
    assert shown.exit_code == 0, shown.output
    needles = ("Preference", "HandOver", "50.0%", "unseen", "0.700 ± 0.100 (2 seeds)", "c_HF", "-0.500")
    for needle in needles:
        assert needle in shown.stdout, shown.stdout
    raw = runner.invoke(app, ["report", str(loop.it2), "--json"])
    assert raw.exit_code == 0, raw.output
    parsed = json.loads(raw.stdout)
    assert parsed["preference"]["seen"]["labels"] == 4 and parsed["labels"]["eval"]["in"] == 7
    missing = runner.invoke(app, ["report", "999"])
    assert missing.exit_code == 1 and "iteration 999 does not exist" in missing.output
    assert len(missing.output.strip().splitlines()) == 1
