from __future__ import annotations

from fastapi import APIRouter, status

from server.api.deps import AdminDep, SessionDep, SettingsDep
from server.schemas.errors import error_responses
from server.schemas.ids import PathId
from server.schemas.iterations import (
    EvaluateAccepted,
    EvaluateRequest,
    IterationCreate,
    IterationCreated,
    IterationDetail,
    IterationsPublic,
)
from server.services import evaluation as evaluation_service
from server.services import iterations as service

PREFIX = "/api/v1/iterations"
router = APIRouter(tags=["iterations"], responses=error_responses(401, 403))
"""The iteration API; the ``/admin`` dashboard page (routes/pages.py) shows it."""


@router.post(
    PREFIX,
    response_model=IterationCreated,
    status_code=status.HTTP_202_ACCEPTED,
    responses=error_responses(400, 422),
)
def start_iteration(body: IterationCreate, session: SessionDep, settings: SettingsDep, _admin: AdminDep):
    """Start an iteration; the workers take it through its phases."""
    return IterationCreated(id=service.create_iteration(session, settings, body).id)


@router.get(PREFIX, response_model=IterationsPublic)
def list_iterations(session: SessionDep, _admin: AdminDep):
    data = service.listed(session)
    return IterationsPublic(data=data, count=len(data))


@router.get(PREFIX + "/{iteration_id}", response_model=IterationDetail, responses=error_responses(404, 422))
def get_iteration(iteration_id: PathId, session: SessionDep, _admin: AdminDep):
    """Phase, progress per phase (current / total), and every job with its status and error."""
    return service.detail(session, iteration_id)


@router.post(
    PREFIX + "/{iteration_id}/cancel",
    response_model=IterationDetail,
    responses=error_responses(404, 409, 422),
)
def cancel_iteration(iteration_id: PathId, session: SessionDep, _admin: AdminDep):
    service.cancel(session, iteration_id)
    return service.detail(session, iteration_id)


@router.post(
    PREFIX + "/{iteration_id}/advance",
    response_model=IterationDetail,
    status_code=status.HTTP_202_ACCEPTED,
    responses=error_responses(404, 409, 422),
)
def advance_iteration(iteration_id: PathId, session: SessionDep, settings: SettingsDep, _admin: AdminDep):
    """End labeling early: the reward model trains on the labels that are in."""
    service.advance(session, settings, iteration_id)
    return service.detail(session, iteration_id)


@router.post(
    PREFIX + "/{iteration_id}/evaluate",
    response_model=EvaluateAccepted,
    status_code=status.HTTP_202_ACCEPTED,
    responses=error_responses(400, 404, 409, 422),
)
def evaluate_iteration(
    iteration_id: PathId,
    session: SessionDep,
    settings: SettingsDep,
    admin: AdminDep,
    body: EvaluateRequest | None = None,
):
    """Make the iteration's eval batch (RM-fine-tuned vs original trajectories, labelled on the same
    page) and send the analysis job (RM scores, diversity, t-SNE) that the report reads. A second
    call returns the same batch and job."""
    return evaluation_service.evaluate(session, settings, iteration_id, body, created_by_id=admin.id)
