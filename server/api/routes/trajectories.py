from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, HTTPException, UploadFile, status
from fastapi.responses import FileResponse

from server.api.deps import AdminDep, ArtifactStoreDep, CurrentUser, SessionDep, SettingsDep
from server.api.media_urls import media_url
from server.config import Settings
from server.db.models import Trajectory
from server.repositories import trajectories as trajectories_repo
from server.schemas.errors import error_responses
from server.schemas.ids import PathId
from server.schemas.trajectories import TrajectoryCreated, TrajectoryPublic
from server.services.errors import TooLarge
from server.services.trajectories import TASK_PATTERN, create_uploaded, may_view
from server.services.videos import DEFAULT_FPS

router = APIRouter(prefix="/api/v1/trajectories", tags=["trajectories"])


async def _read_limited(upload: UploadFile, field: str, limit_bytes: int) -> bytes:
    data = await upload.read(limit_bytes + 1)
    if len(data) > limit_bytes:
        raise TooLarge(f"{field}: larger than the {limit_bytes // (1 << 20)} MB upload limit")
    return data


@router.post(
    "",
    response_model=TrajectoryCreated,
    status_code=status.HTTP_201_CREATED,
    responses=error_responses(400, 401, 403, 413, 422),
)
async def upload_trajectory(
    session: SessionDep,
    store: ArtifactStoreDep,
    settings: SettingsDep,
    _admin: AdminDep,
    task: Annotated[str, Form(pattern=TASK_PATTERN.pattern, description="the task's name, e.g. HandOver")],
    arrays: Annotated[
        UploadFile, File(description=".npz with joint_pos [H, n_hands, 24] and actions [H, n_hands, 20]")
    ],
    video: Annotated[
        UploadFile | None,
        File(description="MP4 or WebM clip (H.264, VP8, VP9 or AV1), one frame per step (H +-1) at fps"),
    ] = None,
    policy: Annotated[
        str | None, Form(min_length=1, max_length=128, description="the external policy's name")
    ] = None,
    fps: Annotated[
        float, Form(gt=0, le=1000, description="the video's playback rate; its H frames last H / fps seconds")
    ] = DEFAULT_FPS,
):
    limit = settings.max_upload_mb << 20
    arrays_bytes = await _read_limited(arrays, "arrays", limit)
    video_bytes = await _read_limited(video, "video", limit) if video is not None else None
    trajectory = create_uploaded(
        session, store, task, policy, arrays_bytes, video_bytes, settings.max_npz_uncompressed_mb << 20, fps
    )
    return TrajectoryCreated(id=trajectory.id, task=trajectory.task, length=trajectory.length)


def _visible(session: SessionDep, user: CurrentUser, trajectory_id: int) -> Trajectory:
    trajectory = trajectories_repo.by_id(session, trajectory_id)
    if trajectory is None or not may_view(session, user, trajectory_id):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"trajectory {trajectory_id} not found")
    return trajectory


def to_public(trajectory: Trajectory, settings: Settings) -> TrajectoryPublic:
    return TrajectoryPublic(
        id=trajectory.id,
        task=trajectory.task,
        length=trajectory.length,
        n_hands=trajectory.n_hands,
        success=trajectory.success,
        episode_return=trajectory.episode_return,
        policy_id=trajectory.policy_id,
        checkpoint_id=trajectory.checkpoint_id,
        video_status=trajectory.video_status,
        video_url=media_url(trajectory.video_path, settings),
        poster_url=media_url(trajectory.poster_path, settings),
        arrays_url=f"/api/v1/trajectories/{trajectory.id}/arrays",
        created_at=trajectory.created_at,
    )


@router.get("/{trajectory_id}", response_model=TrajectoryPublic, responses=error_responses(401, 404, 422))
def get_trajectory(trajectory_id: PathId, session: SessionDep, user: CurrentUser, settings: SettingsDep):
    """Admins: any trajectory. Labelers: only the two of the pair they hold (404 otherwise)."""
    return to_public(_visible(session, user, trajectory_id), settings)


@router.get(
    "/{trajectory_id}/arrays",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}, "description": "The .npz file."}}
    | error_responses(401, 404, 422),
)
def get_arrays(trajectory_id: PathId, session: SessionDep, user: CurrentUser, store: ArtifactStoreDep):
    trajectory = _visible(session, user, trajectory_id)
    path = store.path(trajectory.npz_path)
    if not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"arrays of trajectory {trajectory_id} are missing")
    return FileResponse(
        path, media_type="application/octet-stream", filename=f"trajectory-{trajectory_id}.npz"
    )
