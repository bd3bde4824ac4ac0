"""Broker and result-backend reachability for /healthz, without importing the worker."""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import lru_cache

from celery import Celery
from kombu import Connection

_CACHE_SECONDS = 5.0
_PROBE_TIMEOUT_SECONDS = 2
_PROBE_TASK_ID = "dexprefs-healthz-probe"
"""A task id no task ever has: reading its result is a round trip that changes nothing."""

_last: dict[tuple[str, str], tuple[float, bool, str]] = {}


def _cached(kind: str, url: str, probe: Callable[[str], None]) -> tuple[bool, str]:
    """``(ok, detail)`` of ``probe(url)``, remembered for a few seconds so health checks stay cheap."""
    now = time.monotonic()
    seen = _last.get((kind, url))
    if seen is not None and now - seen[0] < _CACHE_SECONDS:
        return seen[1], seen[2]
    scheme = url.split("://", 1)[0]
    try:
        probe(url)
        ok, detail = True, f"{scheme} reachable"
    except Exception as exc:  # noqa: BLE001  (any failure is reported, not raised)
        ok, detail = False, f"{scheme}: {exc.__class__.__name__}: {exc}"[:300]
    _last[(kind, url)] = (now, ok, detail)
    return ok, detail


def _connect_broker(url: str) -> None:
    with Connection(
        url, connect_timeout=_PROBE_TIMEOUT_SECONDS, transport_options={"max_retries": 0}
    ) as connection:
        connection.ensure_connection(max_retries=1, timeout=_PROBE_TIMEOUT_SECONDS)


def broker_status(url: str) -> tuple[bool, str]:
    """``(ok, detail)`` of connecting to the Celery broker at ``url``."""
    return _cached("broker", url, _connect_broker)


@lru_cache(maxsize=8)
def _probe_app(url: str) -> Celery:
    """A Celery app used only to read results: short timeouts and no retries, so a backend that
    is down answers within seconds (the app that sends tasks keeps Celery's defaults)."""
    app = Celery("dexprefs-healthz", broker="memory://", backend=url, set_as_current=False)
    app.conf.update(
        result_backend_always_retry=False,
        result_backend_max_retries=0,
        redis_socket_connect_timeout=_PROBE_TIMEOUT_SECONDS,
        redis_socket_timeout=_PROBE_TIMEOUT_SECONDS,
        redis_retry_on_timeout=False,
    )
    if url.startswith("db+postgresql"):
        app.conf.database_engine_options = {"connect_args": {"connect_timeout": _PROBE_TIMEOUT_SECONDS}}
    return app


def _read_probe_result(url: str) -> None:
    if url.startswith("rpc://"):
        # rpc results travel as broker messages, so the broker check covers them
        return
    # The database backend connects (and creates its tables) when it is built, so building the
    # backend is part of the probe: a SQLite file it cannot open fails here.
    _probe_app(url).backend.get_task_meta(_PROBE_TASK_ID)


def result_backend_status(url: str) -> tuple[bool, str]:
    """``(ok, detail)`` of reading a (missing) task result from the Celery result backend at ``url``."""
    return _cached("result_backend", url, _read_probe_result)
