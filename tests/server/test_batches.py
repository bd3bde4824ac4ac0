from __future__ import annotations

from sqlalchemy import func, select

from server.db.models import Batch, Pair


def _counts(db) -> tuple[int, int]:
    with db.session() as session:
        return session.scalar(select(func.count(Batch.id))), session.scalar(select(func.count(Pair.id)))


def test_batch_creates_its_pairs(client, admin, upload, db):
    ids = [upload(seed=i) for i in range(4)]
    body = {
        "purpose": "train",
        "pairs": [[ids[0], ids[1]], [ids[2], ids[3]], [ids[0], ids[3]]],
        "labels_per_pair": 2,
    }
    response = client.post("/api/v1/batches", headers=admin.headers, json=body)
    assert response.status_code == 201
    assert response.json()["size"] == 3
    with db.session() as session:
        pairs = session.scalars(
            select(Pair).where(Pair.batch_id == response.json()["id"]).order_by(Pair.id)
        ).all()
    assert [(p.trajectory_a_id, p.trajectory_b_id, p.labels_wanted, p.labels_missing) for p in pairs] == [
        (ids[0], ids[1], 2, 2),
        (ids[2], ids[3], 2, 2),
        (ids[0], ids[3], 2, 2),
    ]


def test_default_labels_per_pair_comes_from_settings(client, admin, upload, db, settings):
    a, b = upload(seed=1), upload(seed=2)
    response = client.post(
        "/api/v1/batches", headers=admin.headers, json={"purpose": "eval", "pairs": [[a, b]]}
    )
    with db.session() as session:
        assert session.get(Batch, response.json()["id"]).labels_per_pair == settings.labels_per_pair


def test_invalid_pairs_are_422_and_store_nothing(client, admin, upload, db):
    a, b = upload(task="HandOver", seed=1), upload(task="HandOver", seed=2)
    other = upload(task="CatchUnderarm", seed=3)
    before = _counts(db)
    for pairs, message in (
        ([[a, b], [a, other]], "different tasks"),
        ([[a, 999_999]], "trajectory 999999 does not exist"),
        ([[a, a]], "paired with itself"),
        ([[a, b], [b, a]], "pairs[1]: the same two trajectories as pairs[0]"),
        ([[a, b], [a, b]], "pairs[1]: the same two trajectories as pairs[0]"),
    ):
        response = client.post(
            "/api/v1/batches", headers=admin.headers, json={"purpose": "train", "pairs": pairs}
        )
        assert response.status_code == 422, pairs
        assert message in response.json()["detail"]
    unknown = client.post(
        "/api/v1/batches",
        headers=admin.headers,
        json={"purpose": "train", "pairs": [[a, b]], "iteration_id": 4242},
    )
    assert unknown.status_code == 422 and "iteration_id: iteration 4242 does not exist" in unknown.text
    assert (
        client.post(
            "/api/v1/batches", headers=admin.headers, json={"purpose": "nope", "pairs": [[a, b]]}
        ).status_code
        == 422
    )
    assert (
        client.post(
            "/api/v1/batches", headers=admin.headers, json={"purpose": "train", "pairs": []}
        ).status_code
        == 422
    )
    assert _counts(db) == before


def test_gold_batch_needs_the_known_answer(client, admin, upload, db):
    a, b = upload(seed=1), upload(seed=2)
    missing = client.post(
        "/api/v1/batches", headers=admin.headers, json={"purpose": "gold", "pairs": [[a, b]]}
    )
    assert missing.status_code == 422 and "gold_preferred" in missing.json()["detail"]
    wrong = client.post(
        "/api/v1/batches",
        headers=admin.headers,
        json={"purpose": "gold", "pairs": [[a, b]], "gold_preferred": [a + b + 100]},
    )
    assert wrong.status_code == 422
    ok = client.post(
        "/api/v1/batches",
        headers=admin.headers,
        json={"purpose": "gold", "pairs": [[a, b]], "gold_preferred": [b]},
    )
    assert ok.status_code == 201
    with db.session() as session:
        assert session.scalars(select(Pair.gold_preferred_id)).all() == [b]


def test_gold_sources_are_the_batch_trajectories_in_first_pair_order(client, admin, upload, db):
    """`dexprefs gold --from-batch` takes its sources from this query: each trajectory once, in the
    order the batch first shows it, not sorted by id."""
    from server.repositories import batches as batches_repo

    a, b, c = (upload(seed=i) for i in range(3))
    body = {"purpose": "train", "pairs": [[c, a], [a, b], [b, c]], "labels_per_pair": 1}
    response = client.post("/api/v1/batches", headers=admin.headers, json=body)
    assert response.status_code == 201, response.text
    with db.session() as session:
        assert batches_repo.trajectory_ids_by_first_pair(session, response.json()["id"]) == [c, a, b]
        assert batches_repo.trajectory_ids_by_first_pair(session, response.json()["id"] + 1) == []
