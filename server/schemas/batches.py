from __future__ import annotations

from pydantic import BaseModel, Field

from server.db.models import BatchPurpose
from server.schemas.ids import RowId


class BatchCreate(BaseModel):
    purpose: BatchPurpose
    pairs: list[tuple[RowId, RowId]] = Field(min_length=1, max_length=100_000)
    labels_per_pair: int | None = Field(default=None, ge=1, le=50)
    """Labels wanted per pair; the server's default when left out."""
    gold_preferred: list[RowId | None] | None = None
    """Gold batches: for each pair, the trajectory id known to be better (or null)."""
    iteration_id: RowId | None = None


class BatchCreated(BaseModel):
    id: int
    size: int
