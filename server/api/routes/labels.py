from __future__ import annotations

from fastapi import APIRouter, Response, status

from server.api.deps import CurrentLabeler, SessionDep, SettingsDep
from server.db.base import utcnow
from server.db.models import Label
from server.repositories import labels as labels_repo
from server.schemas.errors import error_responses
from server.schemas.labels import LabelCreate, LabelPublic, LabelSummary
from server.services.labeling import submit_label

router = APIRouter(prefix="/api/v1/labels", tags=["labels"])


def to_public(label: Label) -> LabelPublic:
    return LabelPublic(
        id=label.id,
        pair_id=label.pair_id,
        choice=label.choice,
        client_token=label.client_token,
        left_trajectory_id=label.left_trajectory_id,
        preferred_trajectory_id=label.preferred_trajectory_id,
        watch_ms=label.watch_ms,
        tags=list(label.tags or []),
        created_at=label.created_at,
    )


@router.post(
    "",
    response_model=LabelPublic,
    status_code=status.HTTP_201_CREATED,
    responses={200: {"description": "the same client_token again: the stored label, nothing new"}}
    | error_responses(
        400,
        401,
        404,
        409,
        422,
        descriptions={
            404: "The pair does not exist.",
            409: "No lease on the pair, or it expired or is another labeler's; the client_token was "
            "used for another pair; the caller labelled the pair already; or it has all its labels.",
        },
    ),
)
def add_label(
    body: LabelCreate, session: SessionDep, settings: SettingsDep, labeler: CurrentLabeler, response: Response
):
    label, created = submit_label(
        session,
        labeler.id,
        body,
        repeat_fraction=settings.repeat_fraction,
        repeat_delay_seconds=settings.repeat_delay_seconds,
    )
    if not created:
        response.status_code = status.HTTP_200_OK
    return to_public(label)


@router.get("/summary", response_model=LabelSummary, responses=error_responses(401))
def my_summary(session: SessionDep, labeler: CurrentLabeler):
    """The caller's label count today (UTC) and in total."""
    today, total = labels_repo.counts_for(
        session, labeler.id, utcnow().replace(hour=0, minute=0, second=0, microsecond=0)
    )
    return LabelSummary(today=today, total=total)
