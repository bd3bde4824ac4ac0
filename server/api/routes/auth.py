from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, status
from fastapi.security import OAuth2PasswordRequestForm

from server.api.deps import SessionDep, SettingsDep
from server.schemas.auth import Token
from server.security import create_access_token
from server.services.users import authenticate

router = APIRouter(prefix="/api/v1/auth", tags=["auth"])


@router.post("/token", response_model=Token)
def issue_token(
    form: Annotated[OAuth2PasswordRequestForm, Depends()], session: SessionDep, settings: SettingsDep
):
    """OAuth2 password flow: form fields ``username`` and ``password``."""
    user = authenticate(session, form.username, form.password)
    if user is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "wrong username or password", headers={"WWW-Authenticate": "Bearer"}
        )
    token, _ = create_access_token(user.id, settings.secret_key, settings.access_token_minutes)
    return Token(access_token=token)
