"""POST /api/v1/iterations/{id}/evaluate over the rows of tests/server/loop_rows.py (no worker):
which fine-tuned and original rollouts it pairs, the eval batch and job it makes, and its errors."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import Batch, BatchPurpose, Iteration, Job, JobStatus, PolicyKind
from tests.server.loop_rows import (
    NOT_READY,
    ROLLOUTS,
    TASKS,
    add_iteration,
    build_loop,
    pairs_of,
    post_evaluate,
)

# --- POST /api/v1/iterations/{id}/evaluate --------------------------------------------------------


def test_evaluate_pairs_each_finetuned_policy_with_its_own_ancestor_rollout_by_rollout(
    client, admin, db, settings, sent
):
    loop = build_loop(db, settings)
    response = post_evaluate(client, admin, loop.it2)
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
    first = post_evaluate(client, admin, loop.it2).json()
    again = post_evaluate(client, admin, loop.it2, {"pairs_per_task": 1})
    assert again.status_code == 202 and again.json() == first
    assert len(sent) == 1  # the job is still queued: nothing sent twice
    with db.session() as session:
        evals = session.scalars(select(Batch.id).where(Batch.purpose == BatchPurpose.eval)).all()
        assert evals == [first["batch_id"]]
        job = session.get(Job, first["job_id"])
        job.status, job.attempts, job.error = JobStatus.failed, 1, "ValueError: broke\ntraceback"
        session.commit()
    third = post_evaluate(client, admin, loop.it2)
    assert third.json() == first and sent[-1] == ("iteration.evaluate", (loop.it2, first["job_id"]))
    with db.session() as session:
        job = session.get(Job, first["job_id"])
        assert job.status == JobStatus.queued and "ValueError: broke" in job.message
        job.status, job.attempts, job.error = JobStatus.running, 2, None
        job.heartbeat_at = utcnow() - timedelta(seconds=settings.stale_job_seconds + 5)
        session.commit()
    assert post_evaluate(client, admin, loop.it2).json() == first and len(sent) == 3  # its worker was lost
    with db.session() as session:
        job = session.get(Job, first["job_id"])
        assert job.status == JobStatus.queued and "last heartbeat" in job.message
        job.status, job.heartbeat_at = JobStatus.running, utcnow()
        session.commit()
    assert post_evaluate(client, admin, loop.it2).json() == first and len(sent) == 3  # alive: left alone


def test_pairs_per_task_caps_each_task_spread_over_seeds(client, admin, db, settings, sent):
    loop = build_loop(db, settings)
    body = post_evaluate(client, admin, loop.it2, {"pairs_per_task": 4, "labels_per_pair": 3}).json()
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
    pairs = pairs_of(db, post_evaluate(client, admin, it3).json()["batch_id"])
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
    assert post_evaluate(client, admin, 999).status_code == 404
    first = post_evaluate(client, admin, loop.it1)
    assert first.status_code == 409
    assert "trained originals only; evaluate an iteration that fine-tuned them" in first.json()["detail"]
    early = post_evaluate(client, admin, loop.it2)
    assert early.status_code == 409 and "has not rendered its trajectories yet" in early.json()["detail"]
    for needle, body in {
        "unknown field(s) pairs; allowed: labels_per_pair, pairs_per_task": {"pairs": 3},
        "greater than or equal to 1": {"pairs_per_task": 0},
    }.items():
        response = post_evaluate(client, admin, loop.it2, body)
        assert response.status_code == 422 and needle in response.text, response.text
    labeler = make_user("labeler")
    assert client.post(f"/api/v1/iterations/{loop.it2}/evaluate", headers=labeler.headers).status_code == 403
    assert client.post(f"/api/v1/iterations/{loop.it2}/evaluate").status_code == 401
    with db.session() as session:
        session.get(Iteration, loop.it2).status = "failed"
        session.commit()
    failed = post_evaluate(client, admin, loop.it2)
    assert failed.status_code == 409 and "is failed" in failed.json()["detail"]
    with db.session() as session:
        it2 = session.get(Iteration, loop.it2)
        it2.status, it2.phase = "running", "labeling"
        session.commit()
    assert post_evaluate(client, admin, loop.it2).status_code == 202  # labeling: every video rendered
    assert sent and all(name == "iteration.evaluate" for name, _ in sent)
