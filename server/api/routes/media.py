from __future__ import annotations

import mimetypes

from fastapi import APIRouter, HTTPException, Query, status
from fastapi.responses import FileResponse

from server.api.deps import ArtifactStoreDep, OptionalUser, SettingsDep
from server.artifacts import UnsafePathError
from server.db.models import Role
from server.schemas.errors import error_responses
from server.security import verify_media_signature

router = APIRouter(tags=["media"])

mimetypes.add_type("video/mp4", ".mp4")
mimetypes.add_type("video/webm", ".webm")


@router.get("/media/{path:path}", response_class=FileResponse, responses=error_responses(401, 403, 404, 422))
def get_media(
    path: str,
    store: ArtifactStoreDep,
    settings: SettingsDep,
    user: OptionalUser,
    expires: int | None = Query(default=None),
    sig: str | None = Query(default=None),
):
    """Artifact files with HTTP range requests (206). Allowed with a valid signed URL (what
    ``video_url`` carries) or for an authenticated admin."""
    signed = (
        expires is not None
        and sig is not None
        and verify_media_signature(path, expires, sig, settings.secret_key)
    )
    if not signed and not (user is not None and user.role == Role.admin):
        if user is None and sig is None:
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "media needs a signed URL or an admin login")
        raise HTTPException(status.HTTP_403_FORBIDDEN, "media URL signature is invalid or expired")
    try:
        file = store.path(path)
    except UnsafePathError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    if not file.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no media at {path!r}")
    media_type = mimetypes.guess_type(file.name)[0] or "application/octet-stream"
    return FileResponse(file, media_type=media_type, headers={"Cache-Control": "private, max-age=3600"})
