"""Dependencies that routes declare: they read like prose in a signature."""

from __future__ import annotations

import time
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from server.artifacts import ArtifactStore
from server.config import Settings
from server.db.models import Role
from server.db.session import Database
from server.repositories import users as users_repo
from server.repositories.users import Principal
from server.security import decode_access_token

SESSION_COOKIE = "dexprefs_session"

oauth2_scheme = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token", auto_error=False)


# The dependencies below do no I/O, so they are coroutines: FastAPI runs a plain ``def``
# dependency in the thread pool, and each such hop cost a labeling round measurable time.
async def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


async def get_database(request: Request) -> Database:
    return request.app.state.db


async def get_session(request: Request) -> AsyncIterator[Session]:
    """One session per request, closed on the event loop.

    A sync generator dependency would run its teardown in the thread pool: under load a request
    that has finished its work would wait there for a free thread, holding its pooled connection,
    until the pool ran dry (QueuePool timeouts at 200 clients). Closing only returns the
    connection to the pool, so it does not block the loop.
    """
    session = request.app.state.db.sessions()
    try:
        yield session
    finally:
        session.close()


async def get_store(request: Request) -> ArtifactStore:
    return request.app.state.store


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
DatabaseDep = Annotated[Database, Depends(get_database)]
SessionDep = Annotated[Session, Depends(get_session)]
ArtifactStoreDep = Annotated[ArtifactStore, Depends(get_store)]


def token_from_request(request: Request, bearer: str | None) -> str | None:
    return bearer or request.cookies.get(SESSION_COOKIE)


class ActiveAccounts:
    """Principals of active accounts by user id, remembered for a few seconds per process.

    Every authenticated request needs its caller; reading the account row each time was a
    third of a label's server time under load (a transaction of three statements, twice per
    label). Only active accounts are remembered, so a new or re-activated account is seen at
    once; one deactivated in the database keeps working for at most ``seconds``.
    """

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self._entries: dict[int, tuple[float, Principal]] = {}

    def get(self, user_id: int) -> Principal | None:
        entry = self._entries.get(user_id)
        if entry is None or time.monotonic() - entry[0] > self.seconds:
            return None
        return entry[1]

    def put(self, principal: Principal) -> None:
        if self.seconds > 0:
            self._entries[principal.id] = (time.monotonic(), principal)


def _read_principal(database: Database, user_id: int) -> Principal | None:
    with database.session() as session:
        return users_repo.active_principal(session, user_id)


async def optional_user(
    request: Request,
    settings: SettingsDep,
    bearer: Annotated[str | None, Depends(oauth2_scheme)],
) -> Principal | None:
    """The caller, from a bearer token or the page's session cookie; None when there is none or
    it is not valid. A remembered account costs no thread hop and no database round-trip."""
    token = token_from_request(request, bearer)
    if not token:
        return None
    claims = decode_access_token(token, settings.secret_key)
    if claims is None:
        return None
    accounts: ActiveAccounts = request.app.state.active_accounts
    principal = accounts.get(claims.user_id)
    if principal is None:
        # Its own short session, closed before the route runs: the request's session (and its
        # pooled connection) is not held while the request queues for a worker thread.
        principal = await run_in_threadpool(_read_principal, request.app.state.db, claims.user_id)
        if principal is not None:
            accounts.put(principal)
    return principal


async def current_user(user: Annotated[Principal | None, Depends(optional_user)]) -> Principal:
    if user is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "not authenticated: send 'Authorization: Bearer <token>' from POST /api/v1/auth/token, or log in",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return user


async def admin_user(user: Annotated[Principal, Depends(current_user)]) -> Principal:
    if user.role != Role.admin:
        raise HTTPException(status.HTTP_403_FORBIDDEN, "admins only")
    return user


OptionalUser = Annotated[Principal | None, Depends(optional_user)]
CurrentUser = Annotated[Principal, Depends(current_user)]
CurrentLabeler = CurrentUser
"""Any active account may label; admins too."""
AdminDep = Annotated[Principal, Depends(admin_user)]
