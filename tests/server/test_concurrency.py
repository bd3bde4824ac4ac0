"""Many labelers at once against a real server process: the lease rules hold under contention."""

from __future__ import annotations

import asyncio
import itertools
import random
import time
import uuid
from collections import Counter, defaultdict
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import httpx
import pytest
from sqlalchemy import delete, func, select, text
from sqlalchemy.engine import Connection
from sqlalchemy.exc import OperationalError

from server.db.models import Label, Lease, Pair
from server.db.session import Database
from server.schemas.labels import LabelCreate
from server.services.labeling import next_pair, submit_label
from tests.conftest import PG_URL

postgresql_only = pytest.mark.skipif(
    not PG_URL, reason="row-lock order: SQLite has one writer at a time and no row locks"
)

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


def _wait_for_a_lock_wait(probe: Connection, timeout: float = 10.0) -> None:
    """Return once some backend of this database waits for a lock: the call under test, blocked
    on the row the test holds."""
    query = text(
        "SELECT count(*) FROM pg_stat_activity "
        "WHERE datname = current_database() AND wait_event_type = 'Lock'"
    )
    deadline = time.monotonic() + timeout
    while probe.execute(query).scalar_one() == 0:
        probe.rollback()
        assert time.monotonic() < deadline, "nothing waited for the row the test holds"
        time.sleep(0.02)
    probe.rollback()


def _submit(db: Database, labeler_id: int, body: LabelCreate) -> tuple[int, bool]:
    with db.session() as session:
        label, created = submit_label(session, labeler_id, body)
        return label.id, created


@postgresql_only
def test_a_submission_waiting_for_its_pair_row_holds_no_lock_on_the_lease(db, client, make_user, make_batch):
    """Next-pair locks pair rows (``FOR UPDATE SKIP LOCKED``) and then writes their lease rows. A
    submission must take the same two rows in that order: had it locked the lease and then waited
    for a pair that a next-pair holds, that next-pair's lease upsert would wait for it in turn (the
    DeadlockDetected 500 seen on PostgreSQL). Here a connection holds the pair the way next-pair's
    candidate query does; while the submission waits for it, the lease row must still be free."""
    make_batch(n_pairs=1)
    labeler = make_user()
    pair_id = client.get("/api/v1/pairs/next", headers=labeler.headers).json()["pair_id"]
    body = LabelCreate(pair_id=pair_id, choice="left", client_token=uuid.uuid4().hex)

    with db.engine.connect() as holder, db.engine.connect() as probe, ThreadPoolExecutor(1) as pool:
        holder.execute(select(Pair.id).where(Pair.id == pair_id).with_for_update())
        submission = pool.submit(_submit, db, labeler.id, body)
        _wait_for_a_lock_wait(probe)
        try:
            lease = probe.execute(
                select(Lease.labeler_id).where(Lease.pair_id == pair_id).with_for_update(nowait=True)
            ).scalar_one()
        except OperationalError as error:
            holder.commit()
            submission.result(timeout=30)
            pytest.fail(f"the submission held the lease row while it waited for the pair row: {error.orig}")
        probe.rollback()
        assert lease == labeler.id
        assert not submission.done(), "the submission must wait for the pair row"
        holder.commit()
        label_id, created = submission.result(timeout=30)

    assert created
    with db.session() as session:
        assert session.scalar(select(Pair.labels_missing).where(Pair.id == pair_id)) == 0
        assert session.scalar(select(func.count(Lease.id))) == 0
        assert session.scalars(select(Label.id)).all() == [label_id]


def _next_pair(db: Database, labeler_id: int) -> int | None:
    with db.session() as session:
        leased = next_pair(session, labeler_id, lease_seconds=600)
        return None if leased is None else leased.pair.id


@postgresql_only
def test_next_pair_never_serves_as_held_a_lease_deleted_while_it_renews_it(db, client, make_user, make_batch):
    """A labeler asking again gets the pair they hold, its lease renewed. When their answer or
    release of that pair deletes the lease while the renewal waits for the row, the renewal
    finds nothing: the pair must then come from the queue, with a lease, not be served as held
    without one (the answer to it would be refused with 409)."""
    make_batch(n_pairs=2)
    labeler = make_user()
    held = client.get("/api/v1/pairs/next", headers=labeler.headers).json()["pair_id"]

    with db.engine.connect() as release, db.engine.connect() as probe, ThreadPoolExecutor(1) as pool:
        release.execute(delete(Lease).where(Lease.pair_id == held))
        asked_again = pool.submit(_next_pair, db, labeler.id)
        _wait_for_a_lock_wait(probe)
        release.commit()
        served = asked_again.result(timeout=30)

    assert served is not None
    with db.session() as session:
        leases = session.execute(select(Lease.pair_id, Lease.labeler_id)).all()
    assert [tuple(row) for row in leases] == [(served, labeler.id)]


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
