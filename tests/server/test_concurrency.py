"""Many labelers at once against a real server process, and the row-lock order of next-pair and
submission on PostgreSQL: the lease rules hold under contention."""

from __future__ import annotations

import asyncio
import time
import uuid
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from sqlalchemy import delete, func, select, text
from sqlalchemy.engine import Connection
from sqlalchemy.exc import OperationalError

from server.db.models import Label, Lease, Pair
from server.db.session import Database
from server.schemas.labels import LabelCreate
from server.services.labeling import next_pair, submit_label
from tests.server.conftest import postgresql_only

LABELERS = 50
PAIRS = 60
LABELS_PER_PAIR = 3
# uvicorn closes a connection that idled for 5 s, httpx's own expiry; a request sent on one
# that the server is closing at that moment fails with "Server disconnected", so the clients
# here never reuse a connection that idled for more than a second.
KEEPALIVE_EXPIRY_S = 1.0


async def _labeler(base: str, username: str, password: str, log: list[tuple[int, str, float, float]]) -> int:
    limits = httpx.Limits(keepalive_expiry=KEEPALIVE_EXPIRY_S)
    async with httpx.AsyncClient(base_url=base, timeout=60, limits=limits) as http:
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

    A request must hold a connection only while it runs: not the one its authentication opened
    while it queues for a thread, nor, once it has answered, its own until a thread is free to
    close its session. Either lets a crowd larger than the thread pool run the connection pool
    dry, and the pool timeout's 500s then break connections.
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
        limits = httpx.Limits(max_connections=150, keepalive_expiry=KEEPALIVE_EXPIRY_S)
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
