"""Label API under load: N concurrent labelers (httpx, async) against a real server process.

Each client loops GET /api/v1/pairs/next -> POST /api/v1/labels; one "round" is both requests.
Two loads per database:
- saturated: every client starts its next round as soon as the last one ends (labels/s, and
  the latency that queueing at that throughput gives: by Little's law the mean round is
  clients / throughput, so p99 < 50 ms at 200 such clients would need > 4000 labels/s);
- paced: each client starts a round every ``clients / rate`` seconds (an offered load of
  ``--rate`` labels/s, default 100: 200 people answering every 2 s), p50/p99 latency.
The baseline is the same load against ``bench/lib/noop_label_server.py`` (the same routes,
token check and validation, no database) with the same worker count, in the same run: the
ceiling that HTTP, FastAPI and the load generator leave on this machine. The ratio is the real
server's saturated labels/s over it.

    .venv/bin/python bench/label_api.py [--clients 200] [--seconds 15] [--workers 2] [--rate 100] [--db sqlite,postgresql]

The clients run on the same 2-core machine as the server, so they take CPU from it. Goal: p99 <
50 ms at 200 clients, >= 1000 labels/s. Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import random
import shutil
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy import create_engine, text

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.lib.seeding import PASSWORD, seed  # noqa: E402
from dexprefs import services  # noqa: E402
from server.migrate import upgrade  # noqa: E402
from server.repositories.databases import scratch_postgres_database  # noqa: E402
from server.security import create_access_token  # noqa: E402

SECRET = "bench-" + "k" * 40
PG_ADMIN_URL = os.environ.get(
    "DEXPREFS_BENCH_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:55432/postgres"
)


async def login(http: httpx.AsyncClient, name: str) -> dict[str, str]:
    token = (await http.post("/api/v1/auth/token", data={"username": name, "password": PASSWORD})).json()
    return {"Authorization": f"Bearer {token['access_token']}"}


async def labeler(
    http: httpx.AsyncClient,
    headers: dict[str, str],
    stop_at: float,
    rounds: list[float],
    errors: list[str],
    period: float | None = None,
) -> None:
    """Label until ``stop_at``; with ``period``, start a round every ``period`` seconds (from a
    random phase, so that the clients do not start in step) instead of back to back."""
    next_start = time.perf_counter() + (random.uniform(0, period) if period else 0)
    while True:
        if period:
            if next_start >= stop_at:
                return
            await asyncio.sleep(max(0.0, next_start - time.perf_counter()))
            next_start += period
        start = time.perf_counter()
        if start >= stop_at:
            return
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


@dataclass
class Load:
    labels_per_s: float
    p50_ms: float
    p99_ms: float
    errors: int

    def line(self) -> str:
        return f"{self.labels_per_s} labels/s, round p50 {self.p50_ms} ms, p99 {self.p99_ms} ms, errors {self.errors}"


def _summary(rounds: list[float], errors: list[str], elapsed: float) -> Load:
    latencies = np.array(rounds) * 1000
    p50, p99 = (float(np.percentile(latencies, q)) for q in (50, 99)) if rounds else (float("nan"),) * 2
    return Load(round(len(rounds) / elapsed, 1), round(p50, 2), round(p99, 2), len(errors))


async def load(
    base: str, tokens: list[str], seconds: float, rate: float, first_username: str | None
) -> tuple[Load, Load]:
    """``(saturated, paced)`` for one server, each measured for ``seconds`` after a warm-up."""
    # One client (and connection) per labeler, as browsers are: one shared httpx pool of 200
    # connections costs the load generator more CPU than the server spends (its throughput fell
    # from 570 to 169 rounds/s against a no-op app when going from 10 to 200 clients).
    https = [httpx.AsyncClient(base_url=base, timeout=60) for _ in tokens]
    try:
        headers = [{"Authorization": f"Bearer {token}"} for token in tokens]
        if first_username is not None:
            # One real login, so that the password flow is part of every run; the other tokens
            # are minted (200 argon2 logins take half a minute and are not what is measured).
            headers[0] = await login(https[0], first_username)
        results = []
        for period in (None, len(tokens) / rate):
            errors: list[str] = []
            warm_stop = time.perf_counter() + 2
            await asyncio.gather(
                *(
                    labeler(http, h, warm_stop, [], errors, period)
                    for http, h in zip(https, headers, strict=True)
                )
            )
            errors.clear()
            rounds: list[float] = []
            started = time.perf_counter()
            stop_at = started + seconds
            await asyncio.gather(
                *(
                    labeler(http, h, stop_at, rounds, errors, period)
                    for http, h in zip(https, headers, strict=True)
                )
            )
            results.append(_summary(rounds, errors, time.perf_counter() - started))
        return results[0], results[1]
    finally:
        await asyncio.gather(*(http.aclose() for http in https))


def serve(app: str, env: dict[str, str], workers: int, factory: bool = False) -> tuple[services.Process, str]:
    """``app`` served by ``workers`` uvicorn processes on a free port, once ``/healthz`` is 200."""
    port = services.free_port()
    extra = ("--no-access-log", "--timeout-keep-alive", "60")
    command = services.api_command(
        port, app=app, factory=factory, workers=workers, log_level="warning", extra=extra
    )
    server = services.spawn(command, env=env, cwd=ROOT)
    base = f"http://127.0.0.1:{port}"
    try:
        services.wait_healthy(base, 60, server, name=app)
    except services.ServiceError:
        services.stop(server)
        raise
    return server, base


def run_baseline(clients: int, seconds: float, workers: int, rate: float) -> tuple[Load, Load]:
    env = os.environ | {"DEXPREFS_SECRET_KEY": SECRET}
    server, base = serve("bench.lib.noop_label_server:app", env, workers)
    try:
        tokens = [create_access_token(i + 1, SECRET, 60)[0] for i in range(clients)]
        saturated, paced = asyncio.run(load(base, tokens, seconds, rate, None))
    finally:
        services.stop(server, grace=20)
    print(f"{'no-op':10s} clients={clients} workers={workers}: saturated {saturated.line()}", flush=True)
    print(f"{'':10s} paced at {rate:g} labels/s: {paced.line()}", flush=True)
    return saturated, paced


def run_one(kind: str, clients: int, seconds: float, workers: int, rate: float) -> tuple[Load, Load]:
    with contextlib.ExitStack() as cleanup:
        tmp = Path(tempfile.mkdtemp(prefix=f"bench-label-{kind}-"))
        cleanup.callback(shutil.rmtree, tmp, ignore_errors=True)
        if kind == "sqlite":
            url = f"sqlite:///{tmp / 'bench.sqlite'}"
        else:
            url = cleanup.enter_context(scratch_postgres_database(PG_ADMIN_URL, "bench"))
        upgrade(url)
        seeded = seed(url, labelers=clients, pairs=int(4000 * seconds) + int(rate * seconds) + 5000)
        engine = create_engine(url)
        with engine.connect() as connection:
            ids = dict(connection.execute(text("SELECT username, id FROM user_account")).all())
        engine.dispose()
        tokens = [create_access_token(ids[n], SECRET, 60)[0] for n in seeded.labeler_names]
        env = os.environ | {
            "DEXPREFS_DATABASE_URL": url,
            "DEXPREFS_BROKER_URL": "memory://",
            "DEXPREFS_ARTIFACTS_DIR": str(tmp / "artifacts"),
            "DEXPREFS_SECRET_KEY": SECRET,
            "DEXPREFS_ENVIRONMENT": "test",
        }
        server, base = serve(services.API_APP, env, workers, factory=True)
        try:
            saturated, paced = asyncio.run(load(base, tokens, seconds, rate, seeded.labeler_names[0]))
        finally:
            services.stop(server, grace=20)
    print(f"{kind:10s} clients={clients} workers={workers}: saturated {saturated.line()}", flush=True)
    print(f"{'':10s} paced at {rate:g} labels/s: {paced.line()}", flush=True)
    return saturated, paced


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
    parser.add_argument("--rate", type=float, default=100, help="offered labels/s of the paced load")
    parser.add_argument("--db", default="sqlite,postgresql")
    args = parser.parse_args()

    baseline, _ = run_baseline(args.clients, args.seconds, args.workers, args.rate)
    results: dict[str, tuple[Load, Load]] = {}
    for kind in args.db.split(","):
        if kind == "postgresql" and not postgres_reachable():
            print(f"postgresql: not reachable at {PG_ADMIN_URL} (make services-start), skipped", flush=True)
            continue
        results[kind] = run_one(kind, args.clients, args.seconds, args.workers, args.rate)
    headline = "sqlite" if "sqlite" in results else next(iter(results))
    value = results[headline][0].labels_per_s
    print(
        json.dumps(
            {
                "metric": f"labels_per_s_{headline}_{args.clients}_clients",
                "value": value,
                "baseline": baseline.labels_per_s,
                "ratio": round(value / baseline.labels_per_s, 3),
                "unit": "labels/s",
                "workers": args.workers,
                "labels_per_s": {k: saturated.labels_per_s for k, (saturated, _) in results.items()},
                "p99_ms": {k: saturated.p99_ms for k, (saturated, _) in results.items()},
                "paced_rate": args.rate,
                "paced_p50_ms": {k: paced.p50_ms for k, (_, paced) in results.items()},
                "paced_p99_ms": {k: paced.p99_ms for k, (_, paced) in results.items()},
                "paced_labels_per_s": {k: paced.labels_per_s for k, (_, paced) in results.items()},
                "errors": {k: saturated.errors + paced.errors for k, (saturated, paced) in results.items()},
            }
        )
    )


if __name__ == "__main__":
    main()
