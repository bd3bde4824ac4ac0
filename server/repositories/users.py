from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import bindparam, func, select
from sqlalchemy.orm import Session

from server.db.base import table_of
from server.db.models import Role, User

_user = table_of(User)


@dataclass(frozen=True)
class Principal:
    """The caller of a request, as authentication found them: what routes may look at."""

    id: int
    username: str
    role: Role


# Every authenticated request runs this; built once (see server/repositories/leases.py for why).
_ACTIVE_PRINCIPAL = select(_user.c.id, _user.c.username, _user.c.role).where(
    _user.c.id == bindparam("user_id"), _user.c.active.is_(True)
)


def active_principal(session: Session, user_id: int) -> Principal | None:
    """The active account with this id, or None (unknown or deactivated)."""
    row = session.connection().execute(_ACTIVE_PRINCIPAL, {"user_id": user_id}).first()
    return None if row is None else Principal(row[0], row[1], row[2])


def by_id(session: Session, user_id: int) -> User | None:
    return session.get(User, user_id)


def by_username(session: Session, username: str) -> User | None:
    return session.scalars(select(User).where(User.username == username)).one_or_none()


def add(session: Session, username: str, password_hash: str, role: Role) -> User:
    user = User(username=username, password_hash=password_hash, role=role, active=True)
    session.add(user)
    session.flush()
    return user


def count(session: Session) -> int:
    """How many accounts exist, deactivated ones included."""
    return int(session.scalar(select(func.count(User.id))) or 0)
