from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import AdminDep, SessionDep
from server.schemas.errors import error_responses
from server.schemas.ids import PathId
from server.schemas.reports import IterationReport, LabelQualityReport
from server.services.quality import label_quality
from server.services.reports import iteration_report

router = APIRouter(prefix="/api/v1/reports", tags=["reports"], responses=error_responses(401, 403))


@router.get("/labelers", response_model=LabelQualityReport)
def labelers_report(session: SessionDep, _admin: AdminDep):
    """Per labeler: labels, median time, Not Sure rate, gold accuracy, self-consistency, agreement."""
    return label_quality(session)


@router.get("/{iteration_id}", response_model=IterationReport, responses=error_responses(404, 422))
def iteration_report_route(iteration_id: PathId, session: SessionDep, _admin: AdminDep):
    """Preference table (Policy+RM / Original / Not Sure per task, seen and unseen), success rates
    (mean +- std over seeds, original vs fine-tuned), c_HF per policy and set beside the RM score,
    diversity and t-SNE paths, labeler agreement. RM scores and diversity appear once the
    ``iteration.evaluate`` job has run (``evaluation.analysed``)."""
    return iteration_report(session, iteration_id)
