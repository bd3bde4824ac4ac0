"""A mixed load on PostgreSQL against a real server process: labelers leasing and answering for
30 s on 5 s leases, answers timed to race their own lease's expiry; no deadlock, no 5xx, and
every label a client was told of stored and counted once."""

from __future__ import annotations

import asyncio
import itertools
import random
import time
import uuid
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import httpx
import pytest
from sqlalchemy import select, text

from server.db.models import Label, Pair
from server.db.session import Database
from tests.server.conftest import postgresql_only

# The mixed load: 20 labelers, 30 s, on leases of 5 s (the shortest the settings allow).
MIXED_LABELERS = 20
MIXED_SECONDS = 30.0
MIXED_LEASE_SECONDS = 5
# Half the labelers hold several pairs (as the page's prefetch does) and answer each in the last
# milliseconds of its lease, so that the pair goes back to the queue while the answer is being
# stored. The other half answer at once, and time their next-pair requests to the moments those
# leases lapse. Such a next-pair locks the lapsed pair (it has the most labels missing, so it
# comes first) and reaches for its lease row while the answer is deleting it: the interleaving
# that deadlocked on PostgreSQL.
LATE_LABELERS = 10
LATE_HELD = 5  # 1 + the most pairs GET /pairs/next may exclude
MIXED_TRAJECTORIES = 18  # C(18, 2) = 153 pairs: the queue moves past a held pair within a lease
MIXED_LABELS_PER_PAIR = 20
LEAD_STEP = 0.002


@dataclass
class _Tally:
    """What the clients saw."""

    statuses: Counter[tuple[str, int]] = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)
    """Every 5xx, dropped connection or wrong answer, with what it said."""
    created: dict[str, tuple[int, int, str]] = field(default_factory=dict)
    """``{client_token: (label_id, pair_id, username)}`` of each answer the server said it stored."""
    refused: set[str] = field(default_factory=set)
    """client_tokens answered 409: nothing may be stored under them."""
    lead: float = 0.0
    """How long before the expected moment a late labeler sends its answer (seconds)."""
    chase_lead: float = 0.0
    """The same for a quick labeler's next-pair request at a lapse."""
    lapses: dict[int, float] = field(default_factory=dict)
    """``{pair_id: when its lease runs out}`` of the late labelers' leases not yet chased (epoch
    seconds; server and test share the clock)."""


class _Labeler:
    """One labeler's HTTP client; every request is counted in the tally."""

    def __init__(self, http: httpx.AsyncClient, username: str, tally: _Tally) -> None:
        self.http, self.username, self.tally = http, username, tally
        self.headers: dict[str, str] = {}

    async def log_in(self, password: str) -> None:
        form = {"username": self.username, "password": password}
        token = (await self.http.post("/api/v1/auth/token", data=form)).json()["access_token"]
        self.headers = {"Authorization": f"Bearer {token}"}

    async def send(self, what: str, method: str, url: str, **kw: Any) -> httpx.Response | None:
        """The response, or None when the connection failed (then it is a failure)."""
        try:
            response = await self.http.request(method, url, headers=self.headers, **kw)
        except httpx.TransportError as error:
            self.tally.failures.append(f"{what}: {type(error).__name__} {error}")
            return None
        self.tally.statuses[(what, response.status_code)] += 1
        if response.status_code >= 500:
            self.tally.failures.append(f"{what} {response.status_code}: {response.text[:300]}")
        return response

    async def lease(self, exclude: list[int]) -> tuple[int, float, float] | None:
        """``(pair_id, lease expiry, lag)``: lag is how long after sending the request the server
        read its clock (the lease begins at that reading; server and test share the clock)."""
        sent_at = time.time()
        response = await self.send("next", "GET", "/api/v1/pairs/next", params={"exclude": exclude})
        if response is None or response.status_code != 200:
            return None
        pair = response.json()
        expires = datetime.fromisoformat(pair["lease_expires_at"]).timestamp()
        return pair["pair_id"], expires, expires - MIXED_LEASE_SECONDS - sent_at

    async def answer(self, what: str, pair_id: int, rng: random.Random) -> httpx.Response | None:
        body = {"pair_id": pair_id, "choice": rng.choice(["left", "right"]), "client_token": uuid.uuid4().hex}
        response = await self.send(what, "POST", "/api/v1/labels", json=body)
        if response is not None and response.status_code == 201:
            self.tally.created[body["client_token"]] = (response.json()["id"], pair_id, self.username)
            if rng.random() < 0.1:
                # The same click again stores nothing and returns the same label.
                again = await self.send(what, "POST", "/api/v1/labels", json=body)
                if again is not None and (again.status_code != 200 or again.json() != response.json()):
                    self.tally.failures.append(
                        f"the same token again: {again.status_code} {again.text[:300]}"
                    )
        elif response is not None and response.status_code == 409:
            self.tally.refused.add(body["client_token"])
        return response


async def _quick_labeler(labeler: _Labeler, deadline: float, rng: random.Random) -> None:
    lag = 0.0
    tally = labeler.tally
    while time.monotonic() < deadline:
        # A late labeler's lease lapses within 50 ms: ask for a pair at that moment (one quick
        # labeler per lapse, so that what it gets tells whether it came too early).
        now = time.time()
        soon = [(t, p) for p, t in tally.lapses.items() if 0 < t - lag - tally.chase_lead - now < 0.05]
        chased = min(soon)[1] if soon else None
        if chased is not None:
            await asyncio.sleep(max(0.0, tally.lapses.pop(chased) - lag - tally.chase_lead - time.time()))
        leased = await labeler.lease([])
        if leased is None:
            await asyncio.sleep(0.05)
            continue
        pair_id, _expires, lag = leased
        if chased is not None:
            # It gets the lapsed pair (it has the most labels missing) only once the server's
            # clock has passed the lapse: steer all chases toward that moment.
            tally.chase_lead += LEAD_STEP if pair_id == chased else -LEAD_STEP
        if rng.random() < 0.05:
            await labeler.send("release", "DELETE", f"/api/v1/pairs/{pair_id}/lease")
        else:
            await labeler.answer("label", pair_id, rng)


async def _late_labeler(labeler: _Labeler, deadline: float, rng: random.Random) -> None:
    async def at_the_lapse(pair_id: int, expires: float, lag: float) -> None:
        await asyncio.sleep(max(0.0, expires - lag - 0.3 - time.time()))
        # The connections idled since the leases were taken and are gone (see _mixed_labeler):
        # open one now, so that the cost of a new connection stays out of the answer's timing.
        await labeler.send("summary", "GET", "/api/v1/labels/summary")
        tally = labeler.tally
        await asyncio.sleep(max(0.0, expires - lag - tally.lead - time.time()))
        response = await labeler.answer("late label", pair_id, rng)
        # The lag varies by tens of milliseconds under this load, and not around the estimate:
        # steer the lead of all late labelers so that about half the answers land in time and
        # half just too late, which puts the server's clock reading near the lapse as often as
        # the noise allows.
        if response is not None and response.status_code in (201, 409):
            tally.lead += LEAD_STEP if response.status_code == 409 else -LEAD_STEP

    while time.monotonic() < deadline:
        held: list[tuple[int, float, float]] = []
        while len(held) < LATE_HELD:
            leased = await labeler.lease([pair_id for pair_id, _e, _l in held])
            if leased is None:
                break
            held.append(leased)
            labeler.tally.lapses[leased[0]] = leased[1]
        if not held:
            await asyncio.sleep(0.05)
            continue
        await asyncio.gather(*(at_the_lapse(*h) for h in held))


async def _mixed_labeler(
    base: str, username: str, password: str, late: bool, deadline: float, seed: int, tally: _Tally
) -> None:
    # A late labeler's connections idle for about a lease; uvicorn closes idle connections after
    # 5 s, and a request sent on one that is closing fails with a ReadError, so never reuse one
    # that idled for more than a second.
    limits = httpx.Limits(keepalive_expiry=1.0)
    async with httpx.AsyncClient(base_url=base, timeout=60, limits=limits) as http:
        labeler = _Labeler(http, username, tally)
        await labeler.log_in(password)
        await (_late_labeler if late else _quick_labeler)(labeler, deadline, random.Random(seed))


@pytest.fixture
def slow_lease_deletes(db: Database) -> Iterator[None]:
    """Every statement that deletes lease rows takes 50 ms longer, its row locks held.

    A deadlock between two transactions needs each to wait while holding what the other wants;
    on an idle server the gap between a submission's first and second statement is a fraction of
    a millisecond, and the test would catch a wrong lock order only by luck. A loaded server
    stretches such gaps when it deschedules a request thread; this stretches one on purpose (a
    trigger in the test database, dropped afterwards). In the right order it costs only time.
    """
    with db.engine.begin() as connection:
        connection.execute(
            text(
                "CREATE FUNCTION test_slow_lease_delete() RETURNS trigger LANGUAGE plpgsql "
                "AS $$ BEGIN PERFORM pg_sleep(0.05); RETURN NULL; END $$"
            )
        )
        connection.execute(
            text(
                "CREATE TRIGGER test_slow_lease_delete AFTER DELETE ON lease "
                "FOR EACH STATEMENT EXECUTE FUNCTION test_slow_lease_delete()"
            )
        )
    yield
    with db.engine.begin() as connection:
        connection.execute(text("DROP TRIGGER test_slow_lease_delete ON lease"))
        connection.execute(text("DROP FUNCTION test_slow_lease_delete()"))


@pytest.mark.slow
@postgresql_only
def test_twenty_labelers_leasing_and_answering_for_30_s_see_no_deadlock_and_no_5xx(
    live_server, client, admin, upload, make_user, db, slow_lease_deletes
):
    """Next-pair and submission interleaved by 20 labelers for 30 s on PostgreSQL, with answers
    timed to race the expiry of their own lease: no 5xx (a deadlock answers 500), and every label
    a client was told about is stored once and counted once off its pair."""
    live_server.stop()
    live_server.env |= {"DEXPREFS_LEASE_SECONDS": str(MIXED_LEASE_SECONDS)}
    live_server.start()
    ids = [upload(seed=i) for i in range(MIXED_TRAJECTORIES)]
    batch = {
        "purpose": "train",
        "pairs": [list(p) for p in itertools.combinations(ids, 2)],
        "labels_per_pair": MIXED_LABELS_PER_PAIR,
    }
    assert client.post("/api/v1/batches", headers=admin.headers, json=batch).status_code == 201
    labelers = [make_user() for _ in range(MIXED_LABELERS)]
    tally = _Tally()

    async def everyone() -> None:
        deadline = time.monotonic() + MIXED_SECONDS
        await asyncio.gather(
            *(
                _mixed_labeler(live_server.url, a.username, a.password, i < LATE_LABELERS, deadline, i, tally)
                for i, a in enumerate(labelers)
            )
        )

    asyncio.run(everyone())

    assert tally.failures == [], (
        f"{len(tally.failures)} failures {tally.failures[:3]}, {dict(tally.statuses)}"
    )
    assert set(code for _what, code in tally.statuses) <= {200, 201, 204, 409}, dict(tally.statuses)
    # The load did what it is for: many rounds, and late answers both just in time and too late.
    assert tally.statuses[("label", 201)] > 200, dict(tally.statuses)
    assert tally.statuses[("late label", 201)] > 0 and tally.statuses[("late label", 409)] > 0

    names = {a.id: a.username for a in labelers}
    with db.session() as session:
        stored = {
            row.client_token: (row.id, row.pair_id, names[row.labeler_id])
            for row in session.execute(select(Label.client_token, Label.id, Label.pair_id, Label.labeler_id))
        }
        counted = dict(session.execute(select(Pair.id, Pair.labels_wanted - Pair.labels_missing)).all())
    assert stored == tally.created, "the labels stored are not the labels the clients were told of"
    assert not tally.refused & stored.keys(), "an answer refused with 409 was stored"
    per_pair = Counter(pair_id for _id, pair_id, _name in stored.values())
    assert {p: n for p, n in counted.items() if n} == dict(per_pair), "labels_missing drifted from the labels"
    assert max(Counter((p, name) for _id, p, name in stored.values()).values()) == 1, (
        "a labeler labelled a pair twice"
    )
