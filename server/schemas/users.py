from __future__ import annotations

import json
from typing import Any

from pydantic import BaseModel, Field, field_validator

from server.db.models import Role

USERNAME_PATTERN = r"^[A-Za-z0-9_.@-]+$"
PROFILE_MAX_BYTES = 4096


class UserCreate(BaseModel):
    username: str = Field(min_length=1, max_length=64, pattern=USERNAME_PATTERN)
    password: str = Field(min_length=8, max_length=256)
    role: Role = Role.labeler
    profile: dict[str, Any] | None = Field(
        default=None,
        description="free JSON object kept with the account, at most 4 KB serialised; synthetic "
        'teachers store their parameters here as {"teacher": {...}}',
    )

    @field_validator("profile")
    @classmethod
    def _small_json(cls, value: dict[str, Any] | None) -> dict[str, Any] | None:
        if value is None:
            return None
        try:
            size = len(json.dumps(value, separators=(",", ":"), allow_nan=False).encode())
        except (TypeError, ValueError) as exc:
            raise ValueError(f"profile must be plain JSON ({exc})") from None
        if size > PROFILE_MAX_BYTES:
            raise ValueError(f"profile is {size} bytes serialised; at most {PROFILE_MAX_BYTES} are allowed")
        return value


class UserPublic(BaseModel):
    id: int
    username: str
    role: Role
    active: bool = True
    profile: dict[str, Any] | None = None
    """Left out of responses when the account has none."""
