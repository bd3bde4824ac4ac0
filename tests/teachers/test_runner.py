"""The teacher loop over HTTP against the real app (FastAPI's TestClient as the transport)."""

from __future__ import annotations

import io
import json
import zipfile
from datetime import timedelta

import numpy as np
import pandas as pd
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select, update

from dexprefs.teachers import Teacher, TeacherError, create_teacher_account, run_teacher
from server.db.base import utcnow
from server.db.models import Label, Lease, Pair

PASSWORD = "teacher-pass-1"
BASE = "http://testserver"


def admin_token(admin) -> str:
    return admin.headers["Authorization"].removeprefix("Bearer ")


@pytest.fixture
def teacher_account(client, admin):
    def make(name: str, teacher: Teacher) -> str:
        assert create_teacher_account(BASE, admin_token(admin), name, PASSWORD, teacher, http=client)
        return name

    return make


def stored_scores(client, admin, teacher: Teacher, trajectory_ids) -> dict[int, float]:
    scores = {}
    for tid in trajectory_ids:
        response = client.get(f"/api/v1/trajectories/{tid}/arrays", headers=admin.headers)
        with np.load(io.BytesIO(response.content)) as npz:
            scores[tid] = teacher.score({k: npz[k] for k in npz.files})
    return scores


def test_an_oracle_labels_a_batch_preferring_the_lower_jerk(client, admin, make_batch, teacher_account, db):
    _batch, pairs = make_batch(n_pairs=5)
    teacher = Teacher(criterion="jerk", seed=1)
    name = teacher_account("oracle-1", teacher)

    stats = run_teacher(BASE, name, PASSWORD, teacher, http=client)

    assert stats.stopped == "empty" and stats.posted == 5 and stats.labels["not_sure"] == 0
    assert stats.errors == stats.conflicts == stats.skipped == 0
    scores = stored_scores(client, admin, teacher, {t for p in pairs for t in p})
    with db.session() as session:
        labels = session.scalars(select(Label)).all()
        shown = {p.id: (p.trajectory_a_id, p.trajectory_b_id) for p in session.scalars(select(Pair))}
        assert session.scalar(select(func.sum(Pair.labels_missing))) == 0
    assert len(labels) == 5
    for label in labels:
        a, b = shown[label.pair_id]
        better = a if scores[a] > scores[b] else b
        assert label.preferred_trajectory_id == better
        shown_right = b if label.left_trajectory_id == a else a
        assert label.choice == ("left" if better == label.left_trajectory_id else "right")
        assert shown_right != label.left_trajectory_id
        assert label.watch_ms is not None and label.watch_ms >= 0
        assert len(label.client_token) == 32


def test_a_409_on_an_expired_lease_moves_on_and_the_pair_is_labelled_later(
    app, admin, make_batch, teacher_account, db
):
    make_batch(n_pairs=3)
    teacher = Teacher()
    name = teacher_account("late-1", teacher)
    expired = []

    def expire_first_lease(request):
        if request.method == "POST" and request.url.path == "/api/v1/labels" and not expired:
            with db.session() as session:
                session.execute(update(Lease).values(expires_at=utcnow() - timedelta(seconds=1)))
                session.commit()
            expired.append(json.loads(request.content)["pair_id"])

    with TestClient(app) as http:
        http.event_hooks = {"request": [expire_first_lease], "response": []}
        stats = run_teacher(BASE, name, PASSWORD, teacher, http=http)

    assert expired and stats.conflicts == 1 and stats.posted == 3 and stats.stopped == "empty"
    with db.session() as session:
        assert session.scalar(select(func.count(Label.id)).where(Label.pair_id == expired[0])) == 1
        assert session.scalar(select(func.sum(Pair.labels_missing))) == 0


def test_skip_releases_the_lease_and_never_asks_for_the_pair_again(
    client, make_batch, teacher_account, make_user, db
):
    make_batch(n_pairs=3)
    skipper = Teacher(skip_threshold=1e9)  # every pair is below it: nothing to learn
    name = teacher_account("skipper", skipper)
    seen = []

    stats = run_teacher(
        BASE, name, PASSWORD, skipper, http=client, on_progress=lambda s: seen.append(s.skipped)
    )

    assert stats.skipped == 3 and stats.posted == 0 and stats.pairs_seen == 3 and stats.stopped == "empty"
    with db.session() as session:
        assert session.scalar(select(func.count(Lease.id))) == 0
        assert session.scalar(select(func.count(Label.id))) == 0
    other = make_user("labeler")
    assert client.get("/api/v1/pairs/next", headers=other.headers).status_code == 200
    assert seen[-1] == 3


def test_more_skipped_pairs_than_exclude_takes_still_ends(client, make_batch, teacher_account, db):
    make_batch(n_pairs=7)
    skipper = Teacher(skip_threshold=1e9)
    name = teacher_account("skipper-7", skipper)
    stats = run_teacher(BASE, name, PASSWORD, skipper, http=client)
    assert stats.stopped == "empty" and stats.posted == 0 and 4 <= stats.skipped <= 7
    with db.session() as session:
        assert session.scalar(select(func.count(Lease.id))) == 0


def test_wait_mode_polls_until_stopped_and_max_labels_stops(client, make_batch, teacher_account):
    make_batch(n_pairs=3)
    teacher = Teacher(beta=1.0)
    name = teacher_account("waiter", teacher)
    first = run_teacher(BASE, name, PASSWORD, teacher, http=client, max_labels=2)
    assert first.stopped == "max_labels" and first.posted == 2

    polls = []
    stats = run_teacher(
        BASE, name, PASSWORD, teacher, http=client, until_empty=False, poll_seconds=0.01,
        stop=lambda: len(polls) >= 3, on_progress=lambda s: polls.append(s.posted),
    )  # fmt: skip
    assert stats.stopped == "stop" and stats.posted == 1


def test_the_profile_is_stored_checked_and_exported_beside_the_labels(client, admin, make_batch):
    make_batch(n_pairs=2)
    teacher = Teacher(criterion="action_magnitude", beta=4.0, eps=0.1, threshold=0.05, gamma=0.9, seed=5)
    token = admin_token(admin)
    assert create_teacher_account(BASE, token, "noisy-5", PASSWORD, teacher, http=client) is True
    assert create_teacher_account(BASE, token, "noisy-5", PASSWORD, teacher, http=client) is False

    login = client.post("/api/v1/auth/token", data={"username": "noisy-5", "password": PASSWORD})
    me = client.get("/api/v1/users/me", headers={"Authorization": f"Bearer {login.json()['access_token']}"})
    assert me.json()["role"] == "labeler" and me.json()["profile"] == {"teacher": teacher.to_profile()}

    with pytest.raises(TeacherError, match="other teacher parameters"):
        run_teacher(BASE, "noisy-5", PASSWORD, Teacher(criterion="jerk"), http=client)
    with pytest.raises(TeacherError, match="login"):
        run_teacher(BASE, "noisy-5", "wrong-password", teacher, http=client)
    assert run_teacher(BASE, "noisy-5", PASSWORD, teacher, http=client).posted == 2

    archive = zipfile.ZipFile(
        io.BytesIO(client.get("/api/v1/exports/preferences", headers=admin.headers).content)
    )
    labelers = pd.read_parquet(io.BytesIO(archive.read("labelers.parquet")))
    labels = pd.read_parquet(io.BytesIO(archive.read("labels.parquet")))
    row = labelers.set_index("labeler").loc["noisy-5"]
    assert json.loads(row["profile"]) == {"teacher": teacher.to_profile()} and row["labels"] == 2
    assert row["role"] == "labeler"
    joined = labels.merge(labelers[["labeler_id", "profile"]], on="labeler_id")
    assert len(joined) == 2 and joined["profile"].notna().all()
    metadata = json.loads(archive.read("metadata.json"))
    assert metadata["counts"]["labelers"] == 1 and "labelers.parquet" in metadata["tables"]
    assert "labelers.parquet" in archive.read("README.md").decode()


def test_a_profile_must_be_a_small_json_object(client, admin):
    def create(profile):
        body = {"username": "p-user", "password": "password-123", "profile": profile}
        return client.post("/api/v1/users", headers=admin.headers, json=body)

    too_big = create({"teacher": {"notes": "x" * 5000}})
    assert too_big.status_code == 422 and "at most 4096" in str(too_big.json()["detail"])
    not_an_object = create(["jerk"])
    assert not_an_object.status_code == 422 and "profile" in str(not_an_object.json()["detail"])
    created = create({"teacher": {"criterion": "jerk"}})
    assert created.status_code == 201 and created.json()["profile"] == {"teacher": {"criterion": "jerk"}}
    plain = client.post(
        "/api/v1/users", headers=admin.headers, json={"username": "q-user", "password": "password-123"}
    )
    assert plain.status_code == 201 and "profile" not in plain.json()


def test_a_trajectory_the_criterion_refuses_is_an_error_and_its_pair_is_left_alone(
    client, make_batch, teacher_account, db
):
    from dexprefs.teachers import CriterionError, register_criterion

    def refuses(_arrays):
        raise CriterionError("no joints I can read")

    register_criterion("test_refuses", refuses, replace=True)
    make_batch(n_pairs=2)
    teacher = Teacher(criterion="test_refuses")
    name = teacher_account("picky", teacher)
    stats = run_teacher(BASE, name, PASSWORD, teacher, http=client, poll_seconds=0.01)
    assert stats.errors == 2 and stats.posted == 0 and stats.stopped == "empty"
    assert "no joints I can read" in stats.last_error
    with db.session() as session:
        assert session.scalar(select(func.count(Lease.id))) == 0


def test_an_unreachable_server_is_a_teacher_error():
    from tests.conftest import free_port

    with pytest.raises(TeacherError, match="ConnectError"):
        run_teacher(f"http://127.0.0.1:{free_port()}", "nobody", PASSWORD, Teacher())
