from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from server.api.deps import CurrentLabeler, SessionDep, SettingsDep
from server.api.media_urls import media_url
from server.schemas.errors import error_responses
from server.schemas.ids import PathId, RowId
from server.schemas.pairs import PairPublic, PairSide
from server.services.labeling import next_pair, release_pair, retry_after_seconds

router = APIRouter(prefix="/api/v1/pairs", tags=["pairs"])


@router.get(
    "/next",
    response_model=PairPublic,
    responses={
        204: {
            "description": "nothing left for this labeler now. With a `Retry-After` header (seconds), "
            "other labelers hold leases on pairs this labeler may still get: ask again then; "
            "without one, nothing more comes until new pairs are queued",
            "headers": {"Retry-After": {"schema": {"type": "integer", "minimum": 1}}},
        }
    }
    | error_responses(401, 422),
)
def get_next_pair(
    session: SessionDep,
    settings: SettingsDep,
    labeler: CurrentLabeler,
    exclude: Annotated[
        list[RowId], Query(max_length=4, description="pairs already on screen (prefetch)")
    ] = [],  # noqa: B006
):
    """Lease the next pair. Left/right order is random per lease and stored with the lease."""
    leased = next_pair(session, labeler.id, settings.lease_seconds, exclude)
    if leased is None:
        retry = retry_after_seconds(session, labeler.id, exclude)
        headers = None if retry is None else {"Retry-After": str(retry)}
        return Response(status_code=status.HTTP_204_NO_CONTENT, headers=headers)

    def side(trajectory_id: int) -> PairSide:
        video_path, poster_path = leased.media[trajectory_id]
        return PairSide(
            trajectory_id=trajectory_id,
            video_url=media_url(video_path, settings),
            poster_url=media_url(poster_path, settings),
        )

    return PairPublic(
        pair_id=leased.pair.id,
        task=leased.pair.task,
        left=side(leased.left_trajectory_id),
        right=side(leased.right_trajectory_id),
        lease_expires_at=leased.expires_at,
    )


@router.delete(
    "/{pair_id}/lease", status_code=status.HTTP_204_NO_CONTENT, responses=error_responses(401, 422)
)
def give_back(pair_id: PathId, session: SessionDep, labeler: CurrentLabeler):
    """Hand a held pair back to the queue (skip, or leaving the page)."""
    release_pair(session, labeler.id, pair_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
