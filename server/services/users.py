from __future__ import annotations

from typing import Any

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.models import Role, User
from server.db.session import begin_write
from server.repositories import users as users_repo
from server.security import hash_password, verify_password, verify_unknown_user
from server.services.errors import Conflict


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
