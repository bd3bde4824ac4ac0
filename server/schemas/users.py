from __future__ import annotations

from pydantic import BaseModel, Field

from server.db.models import Role

USERNAME_PATTERN = r"^[A-Za-z0-9_.@-]+$"


class UserCreate(BaseModel):
    username: str = Field(min_length=1, max_length=64, pattern=USERNAME_PATTERN)
    password: str = Field(min_length=8, max_length=256)
    role: Role = Role.labeler


class UserPublic(BaseModel):
    id: int
    username: str
    role: Role
    active: bool = True
