"""A server killed with SIGKILL in the middle of submissions loses no label it answered 201."""

from __future__ import annotations

import threading
import time
import uuid

import httpx
import pytest
from sqlalchemy import select

from server.db.models import Label


@pytest.mark.slow
def test_sigkill_during_submissions_loses_no_acknowledged_label(live_server, client, admin, make_batch, db):
    make_batch(n_pairs=400, labels_per_pair=1)
    accounts = []
    for i in range(8):
        body = {"username": f"killer-{i}", "password": "password-123"}
        assert client.post("/api/v1/users", headers=admin.headers, json=body).status_code == 201
        token = client.post("/api/v1/auth/token", data=body).json()["access_token"]
        accounts.append({"Authorization": f"Bearer {token}"})

    acknowledged: list[tuple[int, str]] = []
    lock = threading.Lock()
    stop = threading.Event()

    def label_until_stopped(headers: dict[str, str]) -> None:
        with httpx.Client(base_url=live_server.url, timeout=5) as http:
            while not stop.is_set():
                try:
                    pair = http.get("/api/v1/pairs/next", headers=headers)
                    if pair.status_code != 200:
                        return
                    token = uuid.uuid4().hex
                    body = {"pair_id": pair.json()["pair_id"], "choice": "right", "client_token": token}
                    response = http.post("/api/v1/labels", headers=headers, json=body)
                except httpx.HTTPError:
                    return  # the server is gone
                if response.status_code == 201:
                    with lock:
                        acknowledged.append((response.json()["id"], token))

    threads = [threading.Thread(target=label_until_stopped, args=(h,)) for h in accounts]
    for thread in threads:
        thread.start()
    deadline = time.monotonic() + 30
    while len(acknowledged) < 60 and time.monotonic() < deadline:
        time.sleep(0.01)
    live_server.kill()
    stop.set()
    for thread in threads:
        thread.join(10)
    assert len(acknowledged) >= 60, "the server was too slow to reach the kill point"

    live_server.start()  # the same database and artifacts, after the crash
    with db.session() as session:
        stored = {(row.id, row.client_token) for row in session.scalars(select(Label))}
    lost = [entry for entry in acknowledged if entry not in stored]
    assert lost == [], f"{len(lost)} acknowledged labels were lost"
    assert httpx.get(f"{live_server.url}/healthz").status_code == 200
