from __future__ import annotations

from server.config import Settings
from server.security import sign_media_path


def media_url(relative: str | None, settings: Settings) -> str | None:
    """A signed ``/media/...`` URL for a stored artifact, or None when there is none."""
    if not relative:
        return None
    return sign_media_path(relative, settings.secret_key, settings.media_url_seconds)
