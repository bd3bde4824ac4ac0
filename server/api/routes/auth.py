from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, status
from fastapi.security import OAuth2PasswordRequestForm

from server.api.deps import SessionDep, SettingsDep
from server.schemas.auth import Token
from server.schemas.errors import error_responses
from server.security import create_access_token
from server.services.users import login

router = APIRouter(prefix="/api/v1/auth", tags=["auth"])


@router.post("/token", response_model=Token, responses=error_responses(400, 401, 422, 429))
def issue_token(
    request: Request,
    form: Annotated[OAuth2PasswordRequestForm, Depends()],
    session: SessionDep,
    settings: SettingsDep,
):
    """OAuth2 password flow: form fields ``username`` and ``password``. Too many failures for a
    username or from an address give 429 with ``Retry-After`` (settings ``login_*``)."""
    client_ip = request.client.host if request.client else None
    user = login(session, settings, form.username, form.password, client_ip)
    if user is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "wrong username or password", headers={"WWW-Authenticate": "Bearer"}
        )
    token, _ = create_access_token(user.id, settings.secret_key, settings.access_token_minutes)
    return Token(access_token=token)
