from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from server.api.deps import AdminDep, CurrentUser, SessionDep
from server.db.models import User
from server.repositories import users as users_repo
from server.schemas.errors import error_responses
from server.schemas.users import UserCreate, UserPublic
from server.services.users import create_user

router = APIRouter(prefix="/api/v1/users", tags=["users"])


# ``profile`` is left out of the body when the account has none (humans), as before it existed.
@router.post(
    "",
    response_model=UserPublic,
    response_model_exclude_none=True,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(400, 401, 403, 409, 422, descriptions={409: "The username exists."}),
)
def add_user(body: UserCreate, session: SessionDep, _admin: AdminDep):
    user = create_user(session, body.username, body.password, body.role, profile=body.profile)
    return to_public(user)


@router.get(
    "/me", response_model=UserPublic, response_model_exclude_none=True, responses=error_responses(401)
)
def me(caller: CurrentUser, session: SessionDep):
    user = users_repo.by_id(session, caller.id)
    if user is None:  # deleted since the token was issued
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "this account no longer exists")
    return to_public(user)


def to_public(user: User) -> UserPublic:
    return UserPublic(
        id=user.id, username=user.username, role=user.role, active=user.active, profile=user.profile
    )
