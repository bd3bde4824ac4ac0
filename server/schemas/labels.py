from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, Field

from server.db.models import Choice
from server.schemas.ids import RowId

Tag = Literal["twisted_fingers", "over_stretched_hand", "jerky_motion", "fingers_through_object", "other"]


class LabelCreate(BaseModel):
    pair_id: RowId
    choice: Choice
    client_token: str = Field(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")
    """Unique per labeler and click: a resubmission with the same token stores nothing new."""
    watch_ms: int | None = Field(default=None, ge=0, le=24 * 3600 * 1000)
    tags: list[Tag] = Field(default_factory=list, max_length=5)


class LabelPublic(BaseModel):
    id: int
    pair_id: int
    choice: Choice
    client_token: str
    left_trajectory_id: int
    preferred_trajectory_id: int | None
    watch_ms: int | None
    tags: list[str]
    created_at: datetime


class LabelSummary(BaseModel):
    today: int
    total: int
