from __future__ import annotations

import uuid
from datetime import timedelta

from sqlalchemy import func, select, update

from server.db.base import utcnow
from server.db.models import Label, Lease, Pair


def token() -> str:
    return uuid.uuid4().hex


def label(client, account, pair_id: int, choice: str = "left", client_token: str | None = None, **extra):
    body = {"pair_id": pair_id, "choice": choice, "client_token": client_token or token(), **extra}
    return client.post("/api/v1/labels", headers=account.headers, json=body)


def test_next_pair_shape_and_204_when_nothing_left(client, make_user, make_batch):
    _batch, pairs = make_batch(n_pairs=1)
    labeler = make_user("labeler")
    response = client.get("/api/v1/pairs/next", headers=labeler.headers)
    assert response.status_code == 200
    body = response.json()
    assert set(body) == {"pair_id", "task", "left", "right", "lease_expires_at"}
    assert body["task"] == "HandOver"
    assert {body["left"]["trajectory_id"], body["right"]["trajectory_id"]} == set(pairs[0])
    assert body["left"]["video_url"].startswith("/media/")
    assert label(client, labeler, body["pair_id"]).status_code == 201
    empty = client.get("/api/v1/pairs/next", headers=labeler.headers)
    assert empty.status_code == 204 and empty.content == b""


def test_same_pair_again_until_answered_then_never_again(client, make_user, make_batch):
    make_batch(n_pairs=2, labels_per_pair=2)
    labeler = make_user("labeler")
    first = client.get("/api/v1/pairs/next", headers=labeler.headers).json()
    again = client.get("/api/v1/pairs/next", headers=labeler.headers).json()
    assert again["pair_id"] == first["pair_id"]
    for side in ("left", "right"):  # the same trajectories on the same sides (URLs: test_media_urls.py)
        assert again[side]["trajectory_id"] == first[side]["trajectory_id"]
    assert label(client, labeler, first["pair_id"]).status_code == 201
    second = client.get("/api/v1/pairs/next", headers=labeler.headers).json()
    assert second["pair_id"] != first["pair_id"]
    assert label(client, labeler, second["pair_id"]).status_code == 201
    # Both pairs still want a second label, but not from this labeler.
    assert client.get("/api/v1/pairs/next", headers=labeler.headers).status_code == 204


def test_a_leased_pair_is_never_given_to_another_labeler(client, make_user, make_batch, db):
    """...and the other labeler's empty answer says when to ask again (Retry-After, seconds)."""
    make_batch(n_pairs=1, labels_per_pair=3)
    ana, bo = make_user("labeler"), make_user("labeler")
    held = client.get("/api/v1/pairs/next", headers=ana.headers).json()
    waiting = client.get("/api/v1/pairs/next", headers=bo.headers)
    assert waiting.status_code == 204 and 1 <= int(waiting.headers["Retry-After"]) <= 30
    # A lease about to end: Retry-After is the seconds left on it.
    with db.session() as session:
        session.execute(update(Lease).values(expires_at=utcnow() + timedelta(seconds=4.5)))
        session.commit()
    assert client.get("/api/v1/pairs/next", headers=bo.headers).headers["Retry-After"] == "5"
    assert label(client, ana, held["pair_id"]).status_code == 201
    # Ana answered: nothing is held for her, and nothing more comes for her without new pairs.
    assert client.get("/api/v1/pairs/next", headers=bo.headers).json()["pair_id"] == held["pair_id"]
    done = client.get("/api/v1/pairs/next", headers=ana.headers)
    assert done.status_code == 204 and "Retry-After" not in done.headers


def test_pairs_with_most_labels_missing_come_first(client, make_user, make_batch, db):
    make_batch(n_pairs=3, labels_per_pair=2)
    with db.session() as session:
        ids = session.scalars(select(Pair.id).order_by(Pair.id)).all()
        session.execute(update(Pair).where(Pair.id.in_(ids[:2])).values(labels_missing=1))
        session.commit()
    labeler = make_user("labeler")
    assert client.get("/api/v1/pairs/next", headers=labeler.headers).json()["pair_id"] == ids[2]


def test_left_right_order_is_random_and_the_label_stores_what_was_shown(client, make_user, make_batch, db):
    make_batch(n_pairs=40)
    labeler = make_user("labeler")
    lefts_are_a = 0
    for _ in range(40):
        shown = client.get("/api/v1/pairs/next", headers=labeler.headers).json()
        with db.session() as session:
            pair = session.get(Pair, shown["pair_id"])
        lefts_are_a += shown["left"]["trajectory_id"] == pair.trajectory_a_id
        response = label(client, labeler, shown["pair_id"], choice="right")
        assert response.status_code == 201
        stored = response.json()
        assert stored["left_trajectory_id"] == shown["left"]["trajectory_id"]
        assert stored["preferred_trajectory_id"] == shown["right"]["trajectory_id"]
    assert 8 <= lefts_are_a <= 32  # P(outside) < 1e-4 for a fair coin


def test_label_stores_choice_watch_time_and_tags(client, make_user, make_batch, db):
    make_batch(n_pairs=1)
    labeler = make_user("labeler")
    pair = client.get("/api/v1/pairs/next", headers=labeler.headers).json()
    response = label(
        client, labeler, pair["pair_id"], "not_sure", watch_ms=12_345, tags=["jerky_motion", "other"]
    )
    assert response.status_code == 201
    body = response.json()
    assert body["choice"] == "not_sure" and body["preferred_trajectory_id"] is None
    assert body["watch_ms"] == 12_345 and body["tags"] == ["jerky_motion", "other"]
    with db.session() as session:
        assert session.get(Pair, pair["pair_id"]).labels_missing == 0
        assert session.scalar(select(func.count(Lease.id))) == 0
    summary = client.get("/api/v1/labels/summary", headers=labeler.headers).json()
    assert summary == {"today": 1, "total": 1}


def test_same_client_token_returns_the_same_label_and_stores_nothing_new(client, make_user, make_batch, db):
    make_batch(n_pairs=2)
    labeler = make_user("labeler")
    pair = client.get("/api/v1/pairs/next", headers=labeler.headers).json()
    first = label(client, labeler, pair["pair_id"], "left", client_token="click-0001")
    second = label(client, labeler, pair["pair_id"], "left", client_token="click-0001")
    assert (first.status_code, second.status_code) == (201, 200)
    assert first.json() == second.json()
    with db.session() as session:
        assert session.scalar(select(func.count(Label.id))) == 1
        assert session.get(Pair, pair["pair_id"]).labels_missing == 0
    reused = label(client, labeler, pair["pair_id"] + 1, "left", client_token="click-0001")
    assert reused.status_code == 409 and "already used" in reused.json()["detail"]


def test_label_without_lease_foreign_lease_or_expired_lease_is_409(client, make_user, make_batch, db):
    make_batch(n_pairs=2, labels_per_pair=2)
    ana, bo = make_user("labeler"), make_user("labeler")
    with db.session() as session:
        first_pair, second_pair = session.scalars(select(Pair.id).order_by(Pair.id)).all()
    none = label(client, ana, first_pair)
    assert none.status_code == 409 and "no lease" in none.json()["detail"]

    held = client.get("/api/v1/pairs/next", headers=ana.headers).json()["pair_id"]
    foreign = label(client, bo, held)
    assert foreign.status_code == 409 and "leased to another labeler" in foreign.json()["detail"]

    with db.session() as session:
        session.execute(update(Lease).values(expires_at=utcnow() - timedelta(seconds=1)))
        session.commit()
    expired = label(client, ana, held)
    assert expired.status_code == 409 and "expired" in expired.json()["detail"]

    missing = label(client, ana, 987_654)
    assert missing.status_code == 404
    with db.session() as session:
        assert session.scalar(select(func.count(Label.id))) == 0
        assert session.scalars(select(Pair.labels_missing)).all() == [2, 2]
    # The expired lease is free again: the other labeler may take it.
    assert client.get("/api/v1/pairs/next", headers=bo.headers).status_code == 200


def test_invalid_label_bodies_are_422(client, make_user, make_batch):
    make_batch(n_pairs=1)
    labeler = make_user("labeler")
    pair = client.get("/api/v1/pairs/next", headers=labeler.headers).json()["pair_id"]
    for body in (
        {"pair_id": pair, "choice": "both", "client_token": token()},
        {"pair_id": pair, "choice": "left", "client_token": "no"},
        {"pair_id": pair, "choice": "left", "client_token": token(), "tags": ["ugly"]},
        {"pair_id": pair, "choice": "left", "client_token": token(), "watch_ms": -1},
    ):
        assert client.post("/api/v1/labels", headers=labeler.headers, json=body).status_code == 422


def test_prefetch_with_exclude_leases_a_second_pair_and_release_gives_it_back(client, make_user, make_batch):
    make_batch(n_pairs=3)
    ana, bo = make_user("labeler"), make_user("labeler")
    current = client.get("/api/v1/pairs/next", headers=ana.headers).json()["pair_id"]
    upcoming = client.get(f"/api/v1/pairs/next?exclude={current}", headers=ana.headers).json()["pair_id"]
    assert upcoming != current
    assert (
        client.get(f"/api/v1/pairs/next?exclude={current}", headers=ana.headers).json()["pair_id"] == upcoming
    )
    third = client.get("/api/v1/pairs/next", headers=bo.headers).json()["pair_id"]
    assert third not in (current, upcoming)
    assert client.delete(f"/api/v1/pairs/{upcoming}/lease", headers=ana.headers).status_code == 204
    assert label(client, bo, third).status_code == 201
    assert client.get("/api/v1/pairs/next", headers=bo.headers).json()["pair_id"] == upcoming
