"""The labeling page in real headless Chromium: synced playback, keys, idempotent answers."""

from __future__ import annotations

import httpx
import pytest
from playwright.sync_api import Route
from sqlalchemy import select

from server.db.models import Label, Pair
from tests.browser.conftest import h264_clip
from tests.conftest import npz_bytes

pytestmark = pytest.mark.browser
FPS = 30


def _upload(base: str, headers: dict[str, str], seed: int, frames: int) -> int:
    files = {
        "arrays": ("a.npz", npz_bytes(length=frames, seed=seed), "application/octet-stream"),
        "video": ("v.mp4", h264_clip(frames, FPS, seed=seed), "video/mp4"),
    }
    response = httpx.post(
        f"{base}/api/v1/trajectories", headers=headers, data={"task": "HandOver"}, files=files
    )
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _login(page, base: str, username: str, password: str) -> None:
    page.goto(f"{base}/login")
    page.fill("#username", username)
    page.fill("#password", password)
    page.click("button[type=submit]")
    page.wait_for_url(f"{base}/label")


def _visible_pair(page) -> dict:
    return page.evaluate("() => window.dexprefsLabel.current && window.dexprefsLabel.current.pair")


def _times(page) -> list[float]:
    return page.evaluate("() => window.dexprefsLabel.current.slot.player.videos.map(v => v.currentTime)")


def test_label_page_plays_in_sync_takes_keys_and_stores_one_label(
    live_server, client, admin, make_user, db, page, shot
):
    base = live_server.url
    ids = [_upload(base, admin.headers, seed, frames=90) for seed in range(3)]
    batch = {"purpose": "train", "pairs": [[ids[0], ids[1]], [ids[1], ids[2]]], "labels_per_pair": 1}
    assert client.post("/api/v1/batches", headers=admin.headers, json=batch).status_code == 201
    labeler = make_user("labeler", username="lena")

    _login(page, base, "lena", labeler.password)
    page.wait_for_function(
        "() => { const c = window.dexprefsLabel.current; return c && c.slot.player.playing }"
    )
    sizes = page.evaluate(
        "() => window.dexprefsLabel.current.slot.player.videos.map(v => [v.videoWidth, v.videoHeight, v.duration])"
    )
    assert [s[:2] for s in sizes] == [[160, 120], [160, 120]] and all(abs(s[2] - 3.0) < 0.1 for s in sizes)
    shot(page, "label-playing")

    page.wait_for_timeout(700)
    assert max(_times(page)) > 0.3, "videos are not advancing"
    page.keyboard.press("Space")  # pause
    page.wait_for_timeout(200)
    left, right = _times(page)
    assert abs(left - right) < 1 / FPS, f"paused clips differ by {abs(left - right):.3f} s"

    page.eval_on_selector("#scrub", "el => { el.value = '500'; el.dispatchEvent(new Event('input')); }")
    page.wait_for_timeout(300)
    left, right = _times(page)
    assert abs(left - 1.5) < 0.1 and abs(left - right) < 1 / FPS

    page.select_option("#speed", "2")
    page.keyboard.press("Space")  # play at 2x
    page.wait_for_timeout(400)
    samples = []
    for _ in range(5):
        samples.append(page.evaluate("() => window.dexprefsLabel.current.slot.player.drift()"))
        page.wait_for_timeout(100)
    assert max(samples) < 1 / FPS, f"drift during 2x playback: {samples}"
    rates = page.evaluate("() => window.dexprefsLabel.current.slot.player.videos.map(v => v.playbackRate)")
    assert all(abs(r - 2) < 0.6 for r in rates)

    # Answers unlock once both clips have played through.
    page.wait_for_function("() => !document.getElementById('answer-right').disabled", timeout=15000)
    shown = _visible_pair(page)
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight")  # a double press must not store a second label
    page.wait_for_function(
        f"() => {{ const c = window.dexprefsLabel.current; return !c || c.pair.pair_id !== {shown['pair_id']} }}"
    )
    shot(page, "label-next-pair")
    assert page.locator(".videos:visible").count() == 1, "the prefetched pair must stay hidden"
    answers_box = page.locator(".answers").bounding_box()
    assert answers_box["y"] + answers_box["height"] <= 720, (
        "answers must be reachable without scrolling at 1280x720"
    )
    with db.session() as session:
        labels = session.scalars(select(Label).where(Label.pair_id == shown["pair_id"])).all()
    assert len(labels) == 1
    assert labels[0].choice.value == "right"
    assert labels[0].left_trajectory_id == shown["left"]["trajectory_id"]
    assert labels[0].preferred_trajectory_id == shown["right"]["trajectory_id"]
    assert labels[0].watch_ms and labels[0].watch_ms > 1000
    assert page.inner_text("#count-today") == "1"

    second = _visible_pair(page)
    assert second is not None and second["pair_id"] != shown["pair_id"]
    page.wait_for_function("() => !document.getElementById('answer-left').disabled", timeout=15000)
    page.check("input[value=jerky_motion]")
    page.click("#answer-not-sure")
    page.wait_for_selector("#empty", state="visible")
    shot(page, "label-nothing-left")
    assert "Nothing left to label" in page.inner_text("#empty")
    with db.session() as session:
        last = session.scalars(select(Label).where(Label.pair_id == second["pair_id"])).one()
        assert last.choice.value == "not_sure" and last.tags == ["jerky_motion"]
        assert all(m == 0 for m in session.scalars(select(Pair.labels_missing)))


def test_an_answer_answered_with_a_5xx_is_sent_once_more_with_the_same_client_token(
    live_server, client, admin, make_user, db, page
):
    """Three answers, their first POST answered 5xx by route interception: one never reached the
    server, one was stored before its 500, one fails twice. Each is sent exactly twice with the
    same body; the first two are stored once and counted, the third is not stored."""
    base = live_server.url
    ids = [_upload(base, admin.headers, seed, frames=15) for seed in range(4)]
    batch = {"purpose": "train", "pairs": [[ids[i], ids[i + 1]] for i in range(3)], "labels_per_pair": 1}
    assert client.post("/api/v1/batches", headers=admin.headers, json=batch).status_code == 201
    labeler = make_user("labeler")

    posts: list[dict] = []
    mode = {"first": "pass", "then": "pass"}

    def on_labels(route: Route) -> None:
        if route.request.method != "POST":
            route.continue_()
            return
        posts.append(route.request.post_data_json)
        step = mode["first"] if len(posts) == 1 else mode["then"]
        if step == "pass":
            route.continue_()
            return
        if step == "stored, then 500":
            route.fetch()  # the server stores the label; its 201 is replaced below
        route.fulfill(status=500, content_type="application/json", body='{"detail": "internal server error"}')

    page.route("**/api/v1/labels", on_labels)
    _login(page, base, labeler.username, labeler.password)

    def answer(first: str, then: str) -> tuple[dict, list[dict]]:
        """Answer the pair on screen, the first POST handled as ``first`` and later ones as
        ``then``: what was on screen, and the POST bodies the page sent."""
        posts.clear()
        mode.update(first=first, then=then)
        page.wait_for_function("() => !document.getElementById('answer-left').disabled", timeout=15000)
        shown = page.evaluate(
            "() => { const c = window.dexprefsLabel.current; return {pair_id: c.pair.pair_id, token: c.token} }"
        )
        page.keyboard.press("ArrowLeft")
        # Every pair shown gets a new token, the same pair shown again included.
        page.wait_for_function(
            "token => { const c = window.dexprefsLabel.current; return !c || c.token !== token }",
            arg=shown["token"],
        )
        page.wait_for_timeout(1500)  # time enough for a third try, which must not come
        return shown, list(posts)

    tried: list[tuple[dict, list[dict]]] = [
        answer("500 before the server", "pass"),
        answer("stored, then 500", "pass"),
        answer("500 before the server", "500 before the server"),
    ]
    for shown, sent in tried:
        assert len(sent) == 2, sent
        assert sent[0] == sent[1] and sent[0]["client_token"] == shown["token"]
        assert sent[0]["pair_id"] == shown["pair_id"]
    assert len({shown["pair_id"] for shown, _sent in tried}) == 3

    with db.session() as session:
        stored = session.execute(select(Label.client_token, Label.pair_id).order_by(Label.id)).all()
    assert [tuple(row) for row in stored] == [
        (shown["token"], shown["pair_id"]) for shown, _sent in tried[:2]
    ]
    assert page.inner_text("#count-today") == "2"
    # The answer that failed twice is not lost from view: the pair, still leased, is shown again.
    assert _visible_pair(page)["pair_id"] == tried[2][0]["pair_id"]


def _two_pair_batch(base: str, client, admin) -> list[int]:
    ids = [_upload(base, admin.headers, seed, frames=15) for seed in range(3)]
    batch = {"purpose": "train", "pairs": [[ids[0], ids[1]], [ids[1], ids[2]]], "labels_per_pair": 1}
    response = client.post("/api/v1/batches", headers=admin.headers, json=batch)
    assert response.status_code == 201, response.text
    return ids


def test_leaving_the_page_hands_back_the_shown_and_the_prefetched_pair(
    live_server, client, admin, make_user, page
):
    """Leases last 600 s here: another labeler gets both pairs at once only if pagehide released
    the prefetched one as well as the one on screen."""
    base = live_server.url
    _two_pair_batch(base, client, admin)
    first = make_user("labeler")
    _login(page, base, first.username, first.password)
    page.wait_for_function("() => window.dexprefsLabel.held.length === 2", timeout=15000)
    held = sorted(page.evaluate("() => window.dexprefsLabel.held"))

    page.goto("about:blank")  # pagehide
    second = make_user("labeler")
    served: list[int] = []
    for _ in range(50):
        response = httpx.get(f"{base}/api/v1/pairs/next", headers=second.headers, params={"exclude": served})
        if response.status_code == 200:
            served.append(response.json()["pair_id"])
            if len(served) == 2:
                break
        else:
            assert response.status_code == 204, response.text
            page.wait_for_timeout(100)  # the keepalive DELETEs may still be on their way
    assert sorted(served) == held


def test_a_refused_answer_says_why_beside_the_next_pair(live_server, client, admin, make_user, page):
    base = live_server.url
    _two_pair_batch(base, client, admin)
    labeler = make_user("labeler")
    detail = "This pair already has all its labels."

    def refuse(route: Route) -> None:
        if route.request.method != "POST":
            route.continue_()
            return
        route.fulfill(
            status=409, content_type="application/json", body=f'{{"detail": "{detail}", "errors": []}}'
        )

    page.route("**/api/v1/labels", refuse)
    _login(page, base, labeler.username, labeler.password)
    page.wait_for_function("() => !document.getElementById('answer-left').disabled", timeout=15000)
    shown = _visible_pair(page)["pair_id"]
    page.keyboard.press("ArrowLeft")
    page.wait_for_function(
        f"() => {{ const c = window.dexprefsLabel.current; return c && c.pair.pair_id !== {shown} }}"
    )
    assert page.inner_text("#status") == detail
    assert page.inner_text("#count-today") == "0"
