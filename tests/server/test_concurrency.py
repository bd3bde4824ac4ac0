"""Many labelers at once against a real server process: the lease rules hold under contention."""

from __future__ import annotations

import asyncio
import time
import uuid
from collections import defaultdict

import httpx
import pytest
from sqlalchemy import func, select

from server.db.models import Label, Pair

LABELERS = 50
PAIRS = 60
LABELS_PER_PAIR = 3


async def _labeler(base: str, username: str, password: str, log: list[tuple[int, str, float, float]]) -> int:
    async with httpx.AsyncClient(base_url=base, timeout=60) as http:
        token = (
            await http.post("/api/v1/auth/token", data={"username": username, "password": password})
        ).json()
        headers = {"Authorization": f"Bearer {token['access_token']}"}
        done = 0
        while True:
            response = await http.get("/api/v1/pairs/next", headers=headers)
            if response.status_code == 204:
                return done
            assert response.status_code == 200, response.text
            held_from = time.monotonic()
            pair_id = response.json()["pair_id"]
            await asyncio.sleep(0)
            held_until = time.monotonic()
            body = {"pair_id": pair_id, "choice": "left", "client_token": uuid.uuid4().hex}
            posted = await http.post("/api/v1/labels", headers=headers, json=body)
            assert posted.status_code == 201, posted.text
            # A retry of the same click must not add anything.
            again = await http.post("/api/v1/labels", headers=headers, json=body)
            assert again.status_code == 200 and again.json()["id"] == posted.json()["id"]
            log.append((pair_id, username, held_from, held_until))
            done += 1


@pytest.mark.slow
def test_fifty_concurrent_labelers_never_share_a_lease_and_fill_every_pair(
    live_server, client, admin, make_batch, db
):
    make_batch(n_pairs=PAIRS, labels_per_pair=LABELS_PER_PAIR)
    accounts = []
    for i in range(LABELERS):
        name, password = f"worker-{i:02d}", "password-123"
        created = client.post(
            "/api/v1/users", headers=admin.headers, json={"username": name, "password": password}
        )
        assert created.status_code == 201
        accounts.append((name, password))

    log: list[tuple[int, str, float, float]] = []

    async def everyone() -> list[int]:
        return await asyncio.gather(*(_labeler(live_server.url, n, p, log) for n, p in accounts))

    per_labeler = asyncio.run(everyone())
    assert sum(per_labeler) == PAIRS * LABELS_PER_PAIR

    with db.session() as session:
        missing = session.scalars(select(Pair.labels_missing)).all()
        assert missing == [0] * PAIRS
        per_pair_labeler = session.execute(
            select(Label.pair_id, Label.labeler_id, func.count()).group_by(Label.pair_id, Label.labeler_id)
        ).all()
        assert all(n == 1 for *_key, n in per_pair_labeler), "a labeler labelled a pair twice"
        assert session.scalar(select(func.count(Label.id))) == PAIRS * LABELS_PER_PAIR

    # What each client saw: between its lease response and its label request it held the pair, so
    # two labelers' windows on the same pair must never overlap.
    windows: dict[int, list[tuple[float, float, str]]] = defaultdict(list)
    for pair_id, who, start, end in log:
        windows[pair_id].append((start, end, who))
    for spans in windows.values():
        spans.sort()
        for (_s1, e1, w1), (s2, _e2, w2) in zip(spans, spans[1:], strict=False):
            assert e1 <= s2 or w1 == w2, "two labelers held the same pair at once"


@pytest.mark.slow
def test_a_crowd_larger_than_the_connection_pool_queues_instead_of_failing(
    live_server, make_user, make_batch
):
    """150 requests at once against a server with 2-3 pooled connections and 40 request threads.

    A request must hold a connection only while it runs. Before, it kept the one its
    authentication had opened while it queued for a thread, and one that had answered kept its
    own until a thread was free to close its session: a crowd larger than the thread pool ran
    the connection pool dry (the old code fails here: the pool timeout's 500s broke connections).
    """
    live_server.stop()
    live_server.env |= {"DEXPREFS_DATABASE_POOL_SIZE": "1", "DEXPREFS_DATABASE_POOL_TIMEOUT": "3"}
    live_server.start()
    make_batch(n_pairs=20)
    labelers = [make_user() for _ in range(10)]

    async def reload_page(http: httpx.AsyncClient, headers: dict[str, str]) -> list[int]:
        # The same labeler asking again gets the pair they hold: every answer must be 200.
        return [(await http.get("/api/v1/pairs/next", headers=headers)).status_code for _ in range(10)]

    async def crowd() -> list[int]:
        limits = httpx.Limits(max_connections=150)
        async with httpx.AsyncClient(base_url=live_server.url, timeout=60, limits=limits) as http:
            loops = [reload_page(http, labeler.headers) for labeler in labelers for _ in range(15)]
            return [code for codes in await asyncio.gather(*loops) for code in codes]

    codes = asyncio.run(crowd())
    assert len(codes) == 1500
    assert set(codes) == {200}, {code: codes.count(code) for code in set(codes)}
