from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel


class RewardModelPublic(BaseModel):
    id: int
    iteration_id: int | None
    parent_id: int | None
    status: str
    config: dict[str, Any]
    metrics: dict[str, Any]
    created_at: datetime
    download_url: str | None
