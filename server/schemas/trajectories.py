from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel

from server.db.models import VideoStatus


class TrajectoryCreated(BaseModel):
    id: int
    task: str
    length: int


class TrajectoryPublic(BaseModel):
    id: int
    task: str
    length: int
    n_hands: int
    success: bool | None
    episode_return: float | None
    policy_id: int | None
    checkpoint_id: int | None
    video_status: VideoStatus
    video_url: str | None
    poster_url: str | None
    arrays_url: str
    created_at: datetime
