from __future__ import annotations

import io
import zipfile

from fastapi import APIRouter, HTTPException, status
from fastapi.responses import StreamingResponse

from server.api.deps import AdminDep, ArtifactStoreDep, SessionDep
from server.db.models import RewardModel, RewardModelStatus
from server.repositories import reward_models as reward_models_repo
from server.schemas.errors import error_responses
from server.schemas.ids import PathId
from server.schemas.reward_models import RewardModelPublic

router = APIRouter(
    prefix="/api/v1/reward-models", tags=["reward models"], responses=error_responses(401, 403)
)


def to_public(row: RewardModel) -> RewardModelPublic:
    ready = row.status == RewardModelStatus.ready
    return RewardModelPublic(
        id=row.id,
        iteration_id=row.iteration_id,
        parent_id=row.parent_id,
        status=row.status,
        config=row.config,
        metrics=row.metrics,
        created_at=row.created_at,
        download_url=f"/api/v1/reward-models/{row.id}/download" if ready else None,
    )


@router.get("", response_model=list[RewardModelPublic])
def list_reward_models(session: SessionDep, _admin: AdminDep):
    return [to_public(row) for row in reward_models_repo.all_in_order(session)]


@router.get("/{reward_model_id}", response_model=RewardModelPublic, responses=error_responses(404, 422))
def get_reward_model(reward_model_id: PathId, session: SessionDep, _admin: AdminDep):
    row = session.get(RewardModel, reward_model_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"reward model {reward_model_id} not found")
    return to_public(row)


@router.get(
    "/{reward_model_id}/download",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/zip": {}}, "description": "A zip of the reward model."}}
    | error_responses(404, 409, 422, descriptions={409: "The reward model is not ready."}),
)
def download_reward_model(
    reward_model_id: PathId, session: SessionDep, store: ArtifactStoreDep, _admin: AdminDep
):
    """A zip with the TorchScript module (``torch.jit.load(path)(windows [B, 352])``), the
    safetensors state dict, its config and a card with metrics, data summary and parent."""
    row = session.get(RewardModel, reward_model_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"reward model {reward_model_id} not found")
    if row.status != RewardModelStatus.ready or not row.path:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"reward model {reward_model_id} is {row.status}, not ready"
        )
    folder = store.path(row.path)
    files = sorted(p for p in folder.iterdir() if p.is_file())

    def stream():
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for path in files:
                archive.write(path, f"reward-model-{reward_model_id}/{path.name}")
        yield buffer.getvalue()

    return StreamingResponse(
        stream(),
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="reward-model-{reward_model_id}.zip"'},
    )
