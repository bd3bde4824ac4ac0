from __future__ import annotations

from pydantic import BaseModel, Field

from server.db.models import BatchPurpose


class BatchCreate(BaseModel):
    purpose: BatchPurpose
    pairs: list[tuple[int, int]] = Field(min_length=1, max_length=100_000)
    labels_per_pair: int | None = Field(default=None, ge=1, le=50)
    """Labels wanted per pair; the server's default when left out."""
    gold_preferred: list[int | None] | None = None
    """Gold batches: for each pair, the trajectory id known to be better (or null)."""
    iteration_id: int | None = None


class BatchCreated(BaseModel):
    id: int
    size: int
