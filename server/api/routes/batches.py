from __future__ import annotations

from fastapi import APIRouter, status

from server.api.deps import AdminDep, SessionDep, SettingsDep
from server.schemas.batches import BatchCreate, BatchCreated
from server.schemas.errors import error_responses
from server.services.batches import create_batch

router = APIRouter(prefix="/api/v1/batches", tags=["batches"])


@router.post(
    "",
    response_model=BatchCreated,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(400, 401, 403, 422),
)
def add_batch(body: BatchCreate, session: SessionDep, settings: SettingsDep, admin: AdminDep):
    batch = create_batch(session, body, settings.labels_per_pair, admin.id)
    return BatchCreated(id=batch.id, size=batch.size)
