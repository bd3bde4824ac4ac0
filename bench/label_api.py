"""Label API under load: N concurrent labelers (httpx, async) against a real server process.

Each client loops GET /api/v1/pairs/next -> POST /api/v1/labels; one "round" is both requests.
Reports p50/p99 round latency and labels/s, on SQLite and on PostgreSQL (when reachable).

    .venv/bin/python bench/label_api.py [--clients 200] [--seconds 15] [--workers 2] [--db sqlite,postgresql]

The clients run on the same 2-core machine as the server, so they take CPU from it: the numbers
are a lower bound for a server with its own machine. Goal: p99 < 50 ms at 200 clients, >= 1000
labels/s. Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.lib.seeding import PASSWORD, seed  # noqa: E402
from server.migrate import upgrade  # noqa: E402

PG_ADMIN_URL = os.environ.get(
    "DEXPREFS_BENCH_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:55432/postgres"
)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


async def login(http: httpx.AsyncClient, name: str) -> dict[str, str]:
    token = (await http.post("/api/v1/auth/token", data={"username": name, "password": PASSWORD})).json()
    return {"Authorization": f"Bearer {token['access_token']}"}


async def labeler(
    http: httpx.AsyncClient, headers: dict[str, str], stop_at: float, rounds: list[float], errors: list[str]
) -> None:
    while time.perf_counter() < stop_at:
        start = time.perf_counter()
        pair = await http.get("/api/v1/pairs/next", headers=headers)
        if pair.status_code == 204:
            return
        if pair.status_code != 200:
            errors.append(f"next {pair.status_code}")
            continue
        body = {"pair_id": pair.json()["pair_id"], "choice": "left", "client_token": uuid.uuid4().hex}
        posted = await http.post("/api/v1/labels", headers=headers, json=body)
        if posted.status_code != 201:
            errors.append(f"label {posted.status_code}")
            continue
        rounds.append(time.perf_counter() - start)


async def load(base: str, clients: int, seconds: float) -> tuple[list[float], list[str], float]:
    # One client (and connection) per labeler, as browsers are: one shared httpx pool of 200
    # connections costs the load generator more CPU than the server spends (its throughput fell
    # from 570 to 169 rounds/s against a no-op app when going from 10 to 200 clients).
    https = [httpx.AsyncClient(base_url=base, timeout=60) for _ in range(clients)]
    try:
        # Log in first, a few at a time (argon2 is slow on purpose), then measure only labeling.
        tokens: list[dict[str, str]] = []
        for start in range(0, clients, 8):
            tokens += await asyncio.gather(
                *(login(https[i], f"bench-{i}") for i in range(start, min(start + 8, clients)))
            )
        print(
            f"  {clients} clients logged in; 2 s warm-up, then {seconds:g} s measured",
            file=sys.stderr,
            flush=True,
        )
        errors: list[str] = []
        warm_stop = time.perf_counter() + 2
        await asyncio.gather(
            *(
                labeler(http, headers, warm_stop, [], errors)
                for http, headers in zip(https, tokens, strict=True)
            )
        )
        errors.clear()
        rounds: list[float] = []
        started = time.perf_counter()
        stop_at = started + seconds
        await asyncio.gather(
            *(
                labeler(http, headers, stop_at, rounds, errors)
                for http, headers in zip(https, tokens, strict=True)
            )
        )
        return rounds, errors, time.perf_counter() - started
    finally:
        await asyncio.gather(*(http.aclose() for http in https))


def run_one(kind: str, clients: int, seconds: float, workers: int) -> dict[str, float | int | str]:
    tmp = Path(tempfile.mkdtemp(prefix=f"bench-label-{kind}-"))
    if kind == "sqlite":
        url = f"sqlite:///{tmp / 'bench.sqlite'}"
        drop = None
    else:
        admin_url = make_url(PG_ADMIN_URL)
        name = f"bench_{uuid.uuid4().hex[:8]}"
        admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
        with admin.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{name}"'))
        url = admin_url.set(database=name).render_as_string(hide_password=False)

        def drop() -> None:
            with admin.connect() as connection:
                connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
            admin.dispose()

    upgrade(url)
    seed(url, labelers=clients, pairs=int(4000 * seconds) + 5000)
    port = free_port()
    env = os.environ | {
        "DEXPREFS_DATABASE_URL": url,
        "DEXPREFS_BROKER_URL": "memory://",
        "DEXPREFS_ARTIFACTS_DIR": str(tmp / "artifacts"),
        "DEXPREFS_SECRET_KEY": "bench-" + "k" * 40,
        "DEXPREFS_ENVIRONMENT": "test",
    }
    server = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "server.app:create_app", "--factory", "--port", str(port),
         "--workers", str(workers), "--log-level", "warning", "--no-access-log", "--timeout-keep-alive", "60"],
        cwd=ROOT, env=env,
    )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}"
        for _ in range(300):
            try:
                if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.1)
        rounds, errors, elapsed = asyncio.run(load(base, clients, seconds))
    finally:
        server.terminate()
        try:
            server.wait(20)
        except subprocess.TimeoutExpired:
            server.kill()  # a graceful stop waits for keep-alive connections; never leave it behind
            server.wait()
        if drop:
            drop()
    latencies = np.array(rounds) * 1000
    result = {
        "db": kind,
        "clients": clients,
        "workers": workers,
        "labels": len(rounds),
        "labels_per_s": round(len(rounds) / elapsed, 1),
        "p50_ms": round(float(np.percentile(latencies, 50)), 2) if len(rounds) else float("nan"),
        "p99_ms": round(float(np.percentile(latencies, 99)), 2) if len(rounds) else float("nan"),
        "errors": len(errors),
    }
    print(
        f"{kind:10s} clients={clients} workers={workers}: {result['labels_per_s']} labels/s, "
        f"round p50 {result['p50_ms']} ms, p99 {result['p99_ms']} ms, errors {len(errors)}",
        flush=True,
    )
    return result


def postgres_reachable() -> bool:
    try:
        engine = create_engine(PG_ADMIN_URL)
        with engine.connect():
            pass
        engine.dispose()
        return True
    except Exception:  # noqa: BLE001
        return False


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=15)
    parser.add_argument("--workers", type=int, default=2, help="uvicorn worker processes")
    parser.add_argument("--db", default="sqlite,postgresql")
    args = parser.parse_args()

    results = []
    for kind in args.db.split(","):
        if kind == "postgresql" and not postgres_reachable():
            print(f"postgresql: not reachable at {PG_ADMIN_URL} (make services-start), skipped", flush=True)
            continue
        results.append(run_one(kind, args.clients, args.seconds, args.workers))
    sqlite = next((r for r in results if r["db"] == "sqlite"), results[0])
    print(
        json.dumps(
            {
                "metric": f"labels_per_s_{sqlite['db']}_{args.clients}_clients",
                "value": sqlite["labels_per_s"],
                "baseline": None,
                "ratio": None,
                "unit": "labels/s",
                "p99_ms": {r["db"]: r["p99_ms"] for r in results},
                "p50_ms": {r["db"]: r["p50_ms"] for r in results},
                "labels_per_s": {r["db"]: r["labels_per_s"] for r in results},
            }
        )
    )


if __name__ == "__main__":
    main()
