from __future__ import annotations

from fastapi import APIRouter, status

from server.api.deps import AdminDep, CurrentUser, SessionDep
from server.schemas.users import UserCreate, UserPublic
from server.services.users import create_user

router = APIRouter(prefix="/api/v1/users", tags=["users"])


@router.post("", response_model=UserPublic, status_code=status.HTTP_201_CREATED)
def add_user(body: UserCreate, session: SessionDep, _admin: AdminDep):
    user = create_user(session, body.username, body.password, body.role)
    return UserPublic(id=user.id, username=user.username, role=user.role, active=user.active)


@router.get("/me", response_model=UserPublic)
def me(user: CurrentUser):
    return UserPublic(id=user.id, username=user.username, role=user.role, active=user.active)
