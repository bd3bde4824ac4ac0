from __future__ import annotations

import uuid

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from server.app import create_app
from server.db.models import Pair
from server.services.quality import krippendorff_alpha


def _answer(client, account, prefer: str = "a", db=None):
    """Lease a pair and prefer its trajectory a (or b, or not_sure); returns (shown, response)."""
    shown = client.get("/api/v1/pairs/next", headers=account.headers)
    if shown.status_code == 204:
        return None, None
    body = shown.json()
    a_id = _a_ids(db)[body["pair_id"]] if db is not None else None
    if prefer == "not_sure":
        choice = "not_sure"
    else:
        target = a_id if prefer == "a" else None
        if target is None:
            target = next(
                t for t in (body["left"]["trajectory_id"], body["right"]["trajectory_id"]) if t != a_id
            )
        choice = "left" if body["left"]["trajectory_id"] == target else "right"
    response = client.post(
        "/api/v1/labels",
        headers=account.headers,
        json={
            "pair_id": body["pair_id"],
            "choice": choice,
            "client_token": uuid.uuid4().hex,
            "watch_ms": 4000,
        },
    )
    return body, response


def _a_ids(db) -> dict[int, int]:
    with db.session() as session:
        return {p.id: p.trajectory_a_id for p in session.scalars(select(Pair))}


@pytest.fixture
def repeating(settings, make_user, admin):
    app = create_app(settings.model_copy(update={"repeat_fraction": 1.0, "repeat_delay_seconds": 0}))
    with TestClient(app) as test_client:
        yield test_client
    app.state.db.dispose()


def test_repeat_comes_back_only_to_the_same_labeler_with_sides_swapped(repeating, make_batch, make_user, db):
    make_batch(n_pairs=1)
    ana, bo = make_user("labeler"), make_user("labeler")
    first, response = _answer(repeating, ana, "a", db)
    assert response.status_code == 201
    repeat = repeating.get("/api/v1/pairs/next", headers=ana.headers).json()
    assert repeat["pair_id"] != first["pair_id"]
    assert repeat["left"]["trajectory_id"] == first["right"]["trajectory_id"]
    assert repeating.get("/api/v1/pairs/next", headers=bo.headers).status_code == 204
    with db.session() as session:
        row = session.get(Pair, repeat["pair_id"])
        assert (row.repeat_of_id, row.repeat_for_id) == (first["pair_id"], ana.id)


def test_self_consistency_counts_repeats_answered_the_same(repeating, make_batch, make_user, admin, db):
    make_batch(n_pairs=2)
    ana = make_user("labeler")
    with db.session() as session:
        first_original = min(session.scalars(select(Pair.id)))
    for _ in range(4):  # two originals and their two repeats, in whatever order the queue serves them
        shown = repeating.get("/api/v1/pairs/next", headers=ana.headers).json()
        with db.session() as session:
            pair = session.get(Pair, shown["pair_id"])
        # Prefer a on both originals; on repeats, again a for the first original, b for the other.
        prefer_a = pair.repeat_of_id in (None, first_original)
        target = pair.trajectory_a_id if prefer_a else pair.trajectory_b_id
        choice = "left" if shown["left"]["trajectory_id"] == target else "right"
        body = {
            "pair_id": shown["pair_id"],
            "choice": choice,
            "client_token": uuid.uuid4().hex,
            "watch_ms": 4000,
        }
        assert repeating.post("/api/v1/labels", headers=ana.headers, json=body).status_code == 201
    assert repeating.get("/api/v1/pairs/next", headers=ana.headers).status_code == 204
    report = repeating.get("/api/v1/reports/labelers", headers=admin.headers).json()
    row = next(r for r in report["labelers"] if r["labeler_id"] == ana.id)
    assert row["labels"] == 4 and row["repeats"] == 2 and row["self_consistency"] == 0.5
    assert row["median_watch_ms"] == 4000


def test_repeats_wait_for_their_delay(settings, make_batch, make_user):
    app = create_app(settings.model_copy(update={"repeat_fraction": 1.0, "repeat_delay_seconds": 3600}))
    with TestClient(app) as test_client:
        make_batch(n_pairs=1)
        ana = make_user("labeler")
        _, response = _answer(test_client, ana, "not_sure")
        assert response.status_code == 201
        assert test_client.get("/api/v1/pairs/next", headers=ana.headers).status_code == 204
    app.state.db.dispose()


def test_gold_accuracy_and_not_sure_rate(client, admin, upload, make_user, db):
    ids = [upload(seed=i) for i in range(4)]
    body = {
        "purpose": "gold",
        "pairs": [[ids[0], ids[1]], [ids[2], ids[3]]],
        "gold_preferred": [ids[0], ids[2]],
    }
    assert (
        client.post("/api/v1/batches", headers=admin.headers, json=body | {"labels_per_pair": 2}).status_code
        == 201
    )
    right, wrong = make_user("labeler", username="right"), make_user("labeler", username="wrong")
    for _ in range(2):
        _answer(client, right, "a", db)
    _answer(client, wrong, "b", db)
    _answer(client, wrong, "not_sure", db)
    report = client.get("/api/v1/reports/labelers", headers=admin.headers).json()
    rows = {r["username"]: r for r in report["labelers"]}
    assert rows["right"]["gold_accuracy"] == 1.0 and rows["right"]["not_sure_rate"] == 0.0
    assert rows["wrong"]["gold_accuracy"] == 0.0 and rows["wrong"]["not_sure_rate"] == 0.5
    assert rows["right"]["agreement"] == 0.0 and rows["right"]["shared_labels"] == 2
    assert report["pairs_with_two_or_more_labels"] == 2


def test_krippendorff_alpha_against_hand_computed_values():
    # Two units, two raters: (a, a) and (a, b). Do = 2/4, De = 2*3*1/(4*3) = 1/2 -> alpha = 0.
    assert krippendorff_alpha([[0, 0], [0, 1]]) == pytest.approx(0.0)
    assert krippendorff_alpha([[0, 0], [1, 1], [2, 2]]) == pytest.approx(1.0)
    assert krippendorff_alpha([[0]]) is None


def test_labelers_page_for_admins_only(client, admin, make_user, make_batch):
    make_batch(n_pairs=1)
    labeler = make_user("labeler", username="pia")
    _answer(client, labeler, "not_sure")
    client.cookies.set("dexprefs_session", admin.headers["Authorization"].split()[1])
    page = client.get("/admin/labelers")
    assert page.status_code == 200 and "pia" in page.text and "Krippendorff" in page.text
    client.cookies.set("dexprefs_session", labeler.headers["Authorization"].split()[1])
    assert client.get("/admin/labelers").status_code == 403
    assert client.get("/api/v1/reports/labelers", headers=labeler.headers).status_code == 403


def _estimates(model: str, values: dict[int, float]) -> dict:
    parameter = {"mistake": "eps", "temperature": "beta"}[model]
    return {
        "model": model,
        "parameter": parameter,
        "labelers": [{"labeler_id": u, "labels": 10 + u, parameter: v} for u, v in values.items()]
        + [{"labeler_id": None, "labels": 3, parameter: 0.3}],  # labels of no known labeler are skipped
    }


def test_report_shows_the_newest_rm_labeler_estimates_beside_agreement(
    client, admin, make_user, make_batch, db
):
    from server.db.models import RewardModel

    make_batch(n_pairs=2, labels_per_pair=2)
    ana, bo = make_user("labeler", username="ana"), make_user("labeler", username="bo")
    for account in (ana, bo):
        while _answer(client, account, "a", db)[1] is not None:
            pass
    report = client.get("/api/v1/reports/labelers", headers=admin.headers).json()
    assert report["labeler_model"] is None
    assert all(r["rm_flip_probability"] is None and r["rm_temperature"] is None for r in report["labelers"])

    with db.session() as session:
        older = RewardModel(status="ready", metrics={"labeler_model": _estimates("mistake", {ana.id: 0.9})})
        chosen = RewardModel(
            status="ready",
            metrics={"val_loss": 0.5, "labeler_model": _estimates("mistake", {ana.id: 0.04, bo.id: 0.31})},
        )
        session.add_all([older, chosen])
        session.flush()
        # Newer, but one has no estimates (trained with labeler_model none) and one is not ready.
        session.add(RewardModel(status="ready", metrics={"val_loss": 0.4}))
        session.add(
            RewardModel(
                status="training", metrics={"labeler_model": _estimates("temperature", {ana.id: 2.0})}
            )
        )
        session.commit()
        chosen_id = chosen.id

    report = client.get("/api/v1/reports/labelers", headers=admin.headers).json()
    assert report["labeler_model"] == {
        "reward_model_id": chosen_id,
        "iteration_id": None,
        "labeler_model": "mistake",
    }
    rows = {r["username"]: r for r in report["labelers"]}
    assert (rows["ana"]["rm_flip_probability"], rows["ana"]["rm_labels"]) == (0.04, 10 + ana.id)
    assert (rows["bo"]["rm_flip_probability"], rows["bo"]["rm_labels"]) == (0.31, 10 + bo.id)
    assert rows["ana"]["rm_temperature"] is None and rows["ana"]["agreement"] == 1.0

    with db.session() as session:
        session.add(
            RewardModel(status="ready", metrics={"labeler_model": _estimates("temperature", {bo.id: 0.25})})
        )
        session.commit()
    report = client.get("/api/v1/reports/labelers", headers=admin.headers).json()
    rows = {r["username"]: r for r in report["labelers"]}
    assert report["labeler_model"]["labeler_model"] == "temperature"
    assert rows["bo"]["rm_temperature"] == 0.25 and rows["bo"]["rm_flip_probability"] is None
    assert rows["ana"]["rm_temperature"] is None  # not in that RM's training split

    client.cookies.set("dexprefs_session", admin.headers["Authorization"].split()[1])
    page = client.get("/admin/labelers")
    assert page.status_code == 200 and "RM &beta;" in page.text and "0.25" in page.text
