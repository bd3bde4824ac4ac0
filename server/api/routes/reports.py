from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import AdminDep, SessionDep
from server.schemas.reports import LabelQualityReport
from server.services.quality import label_quality

router = APIRouter(prefix="/api/v1/reports", tags=["reports"])


@router.get("/labelers", response_model=LabelQualityReport)
def labelers_report(session: SessionDep, _admin: AdminDep):
    """Per labeler: labels, median time, Not Sure rate, gold accuracy, self-consistency, agreement."""
    return label_quality(session)
