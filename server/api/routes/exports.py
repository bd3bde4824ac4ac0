from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, Query, status
from fastapi.responses import StreamingResponse

from server.api.deps import AdminDep, ArtifactStoreDep, DatabaseDep, SessionDep
from server.db.models import Batch
from server.schemas.errors import error_responses
from server.schemas.ids import MAX_ID
from server.services.exports import stream_preferences

router = APIRouter(prefix="/api/v1/exports", tags=["exports"])


@router.get(
    "/preferences",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/zip": {}}, "description": "A streamed zip."}}
    | error_responses(401, 403, 404, 422),
)
def export_preferences(
    db: DatabaseDep,
    session: SessionDep,
    store: ArtifactStoreDep,
    _admin: AdminDep,
    batch: int | None = Query(
        default=None, ge=1, le=MAX_ID, description="only this batch; all batches when left out"
    ),
    format: Literal["parquet"] = Query(default="parquet"),
):
    """A streamed zip: Parquet tables, npz arrays, metadata.json and a dataset card."""
    if batch is not None and session.get(Batch, batch) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"batch {batch} not found")
    name = f"dexprefs-preferences-{'batch-' + str(batch) if batch is not None else 'all'}.zip"
    return StreamingResponse(
        stream_preferences(db.sessions, store, batch),
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )
