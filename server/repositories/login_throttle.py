"""Failed-login counters: one row per key, incremented by a single upsert on SQLite and PostgreSQL."""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import case, delete, func, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from server.db.base import table_of
from server.db.models import LoginThrottle

_throttle = table_of(LoginThrottle)


def locked_until(session: Session, keys: list[str], now: datetime) -> datetime | None:
    """The latest lockout among ``keys`` that has not ended yet, or None."""
    return session.scalar(
        select(func.max(_throttle.c.locked_until)).where(
            _throttle.c.key.in_(keys), _throttle.c.locked_until > now
        )
    )


def record_failure(session: Session, key: str, now: datetime, window: timedelta) -> int:
    """Count one failure for ``key``; a window older than ``window`` starts again at 1. Returns the
    count in the current window."""
    dialect = postgresql if session.get_bind().dialect.name == "postgresql" else sqlite
    expired = _throttle.c.window_started_at < now - window
    statement = (
        dialect.insert(_throttle)
        .values(key=key, failures=1, window_started_at=now, locked_until=None)
        .on_conflict_do_update(
            index_elements=[_throttle.c.key],
            set_={
                "failures": case((expired, 1), else_=_throttle.c.failures + 1),
                "window_started_at": case((expired, now), else_=_throttle.c.window_started_at),
            },
        )
        .returning(_throttle.c.failures)
    )
    return int(session.execute(statement).scalar_one())


def lock(session: Session, key: str, until: datetime, now: datetime) -> None:
    """Refuse ``key`` until ``until``; its count starts again."""
    session.execute(
        update(_throttle)
        .where(_throttle.c.key == key)
        .values(locked_until=until, failures=0, window_started_at=now)
    )


def clear(session: Session, key: str) -> None:
    session.execute(delete(_throttle).where(_throttle.c.key == key))


def locked_usernames(session: Session, now: datetime) -> dict[str, datetime]:
    """``{username: locked_until}`` of the accounts locked now."""
    rows = session.execute(
        select(_throttle.c.key, _throttle.c.locked_until).where(
            _throttle.c.key.startswith("user:"), _throttle.c.locked_until > now
        )
    )
    return {key.removeprefix("user:"): until for key, until in rows}
