from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel


class PairSide(BaseModel):
    trajectory_id: int
    video_url: str | None
    poster_url: str | None = None


class PairPublic(BaseModel):
    pair_id: int
    task: str
    left: PairSide
    right: PairSide
    lease_expires_at: datetime
