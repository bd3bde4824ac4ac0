"""Gold and repeat pairs through the real page: the answers are recorded and reported."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from server.db.models import Label, Pair
from tests.browser.test_label_page import _login, _upload, _visible_pair

pytestmark = pytest.mark.browser


@pytest.fixture
def settings(settings):
    # Every answer comes back at once (sides swapped), and answers unlock without full viewing.
    return settings.model_copy(
        update={"repeat_fraction": 1.0, "repeat_delay_seconds": 0, "require_full_view": False}
    )


def _answer(page, key: str) -> dict:
    page.wait_for_function(
        "() => { const c = window.dexprefsLabel.current; return c && !document.getElementById('answer-left').disabled }"
    )
    shown = _visible_pair(page)
    page.keyboard.press(key)
    page.wait_for_function(
        f"() => {{ const c = window.dexprefsLabel.current; return !c || c.pair.pair_id !== {shown['pair_id']} }}"
    )
    return shown


def test_gold_and_repeat_answers_are_recorded(live_server, client, admin, make_user, db, page, shot):
    original, jittered = (_upload(live_server.url, admin.headers, seed, frames=30) for seed in (1, 2))
    body = {"purpose": "gold", "pairs": [[original, jittered]], "gold_preferred": [original]}
    assert client.post("/api/v1/batches", headers=admin.headers, json=body).status_code == 201
    labeler = make_user("labeler", username="gwen")
    _login(page, live_server.url, "gwen", labeler.password)

    first = _answer(page, "ArrowLeft")
    picked_first = first["left"]["trajectory_id"]
    page.wait_for_function("() => window.dexprefsLabel.current !== null")
    repeat = _visible_pair(page)
    assert repeat["left"]["trajectory_id"] == first["right"]["trajectory_id"], (
        "the repeat shows the sides swapped"
    )
    shot(page, "label-repeat-pair")
    # Pick the same trajectory again: it is on the right now.
    _answer(page, "ArrowRight")
    page.wait_for_selector("#empty", state="visible")

    with db.session() as session:
        labels = session.scalars(select(Label).order_by(Label.id)).all()
        pairs = {p.id: p for p in session.scalars(select(Pair))}
    assert [label.preferred_trajectory_id for label in labels] == [picked_first, picked_first]
    assert pairs[labels[1].pair_id].repeat_of_id == labels[0].pair_id
    report = client.get("/api/v1/reports/labelers", headers=admin.headers).json()
    row = next(r for r in report["labelers"] if r["username"] == "gwen")
    assert row["gold_labels"] == 2 and row["repeats"] == 1 and row["self_consistency"] == 1.0
    assert row["gold_accuracy"] == (1.0 if picked_first == original else 0.0)
