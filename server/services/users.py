from __future__ import annotations

import math
from datetime import timedelta
from typing import Any

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.config import Settings
from server.db.base import utcnow
from server.db.models import Role, User
from server.db.session import begin_write
from server.repositories import login_throttle as throttle_repo
from server.repositories import users as users_repo
from server.security import hash_password, verify_password, verify_unknown_user
from server.services.errors import Conflict, Throttled


def create_user(
    session: Session, username: str, password: str, role: Role, *, profile: dict[str, Any] | None = None
) -> User:
    """A new account; ``profile`` is free JSON kept with it (a synthetic teacher's parameters)."""
    password_hash = hash_password(password)  # slow on purpose: before the write lock, not under it
    begin_write(session)
    if users_repo.by_username(session, username) is not None:
        raise Conflict(f"user {username!r} already exists")
    try:
        user = users_repo.add(session, username, password_hash, role)
        if profile is not None:
            user.profile = profile
        session.commit()
    except IntegrityError:
        session.rollback()
        raise Conflict(f"user {username!r} already exists") from None
    return user


def login(
    session: Session, settings: Settings, username: str, password: str, client_ip: str | None
) -> User | None:
    """``authenticate`` behind per-username and per-address limits on failed attempts.

    A locked username or address raises Throttled (429 with Retry-After) before any password is
    checked; each failure counts against both keys, and the key that reaches its limit is locked
    for ``login_lockout_seconds``. A success clears the username's count, not the address's.
    """
    now = utcnow()
    user_key = f"user:{username[:150]}"
    limits = {user_key: settings.login_failures_per_user}
    if client_ip:
        limits[f"ip:{client_ip[:150]}"] = settings.login_failures_per_ip
    until = throttle_repo.locked_until(session, list(limits), now)
    session.commit()
    if until is not None:
        seconds = max(1, math.ceil((until - now).total_seconds()))
        raise Throttled(f"too many failed logins; try again in {seconds} s", retry_after=seconds)
    user = authenticate(session, username, password)
    begin_write(session)
    if user is not None:
        throttle_repo.clear(session, user_key)
    else:
        window = timedelta(seconds=settings.login_window_seconds)
        for key, limit in limits.items():
            if throttle_repo.record_failure(session, key, now, window) >= limit:
                throttle_repo.lock(session, key, now + timedelta(seconds=settings.login_lockout_seconds), now)
    session.commit()
    return user


def authenticate(session: Session, username: str, password: str) -> User | None:
    user = users_repo.by_username(session, username)
    # End the read transaction first: argon2 is deliberately slow, and a pooled connection held
    # through it starves the other requests under a burst of logins.
    session.commit()
    if user is None:
        verify_unknown_user(password)
        return None
    if not verify_password(user.password_hash, password) or not user.active:
        return None
    return user
