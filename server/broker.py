"""Broker reachability for /healthz, without importing the worker."""

from __future__ import annotations

import time

from kombu import Connection

_CACHE_SECONDS = 5.0
_last: tuple[float, str, bool, str] | None = None


def broker_status(url: str) -> tuple[bool, str]:
    """``(ok, detail)``; cached for a few seconds so health checks stay cheap."""
    global _last
    now = time.monotonic()
    if _last is not None and _last[1] == url and now - _last[0] < _CACHE_SECONDS:
        return _last[2], _last[3]
    transport = url.split("://", 1)[0]
    try:
        with Connection(url, connect_timeout=2, transport_options={"max_retries": 0}) as connection:
            connection.ensure_connection(max_retries=1, timeout=2)
        ok, detail = True, f"{transport} reachable"
    except Exception as exc:  # noqa: BLE001
        ok, detail = False, f"{transport}: {exc.__class__.__name__}: {exc}"[:300]
    _last = (now, url, ok, detail)
    return ok, detail
