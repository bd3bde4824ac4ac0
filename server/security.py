"""Password hashing, access tokens and signed media URLs."""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from functools import lru_cache

import jwt
from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

from server.schemas.ids import MAX_ID

_hasher = PasswordHasher()
TOKEN_ALGORITHM = "HS256"


def hash_password(password: str) -> str:
    return _hasher.hash(password)


@lru_cache(maxsize=1)
def _unknown_user_hash() -> str:
    """A hash of a random secret with the same argon2 parameters, checked when no account matches."""
    return _hasher.hash(secrets.token_urlsafe(32))


def verify_unknown_user(password: str) -> None:
    """Spend the same argon2 work as a real check, so a login's time does not tell whether a name exists."""
    verify_password(_unknown_user_hash(), password)


def verify_password(password_hash: str, password: str) -> bool:
    try:
        return _hasher.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False


@dataclass(frozen=True)
class TokenClaims:
    user_id: int
    expires_at: datetime


def create_access_token(user_id: int, secret: str, minutes: int) -> tuple[str, datetime]:
    expires_at = datetime.now(UTC) + timedelta(minutes=minutes)
    token = jwt.encode({"sub": str(user_id), "exp": expires_at}, secret, algorithm=TOKEN_ALGORITHM)
    return token, expires_at


def decode_access_token(token: str, secret: str) -> TokenClaims | None:
    """The claims of a valid, unexpired token; None for anything else."""
    try:
        payload = jwt.decode(token, secret, algorithms=[TOKEN_ALGORITHM], options={"require": ["exp", "sub"]})
        user_id = int(payload["sub"])
        if not 1 <= user_id <= MAX_ID:  # a signed id outside the API's id range is no user
            return None
        return TokenClaims(user_id, datetime.fromtimestamp(payload["exp"], UTC))
    except (jwt.PyJWTError, ValueError, KeyError, TypeError):
        return None


def _media_signature(path: str, expires: int, secret: str) -> str:
    message = f"{path}\n{expires}".encode()
    return hmac.new(secret.encode(), message, hashlib.sha256).hexdigest()[:32]


def media_expiry_step(seconds: int) -> int:
    """The step the expiry time of a media URL is rounded up to: a quarter of its lifetime, at most
    300 s, so that a URL lives between ``seconds`` and ``1.25 * seconds``."""
    return max(1, min(300, seconds // 4))


def sign_media_path(path: str, secret: str, seconds: int) -> str:
    """A ``/media/...`` URL that works without cookies (a <video> tag, a teacher) until it expires.

    The expiry is rounded up to :func:`media_expiry_step`, so the same file signed again within one
    step (a leased pair served once more, a reloaded page) has the same URL and the browser's cache
    answers instead of a second download."""
    step = media_expiry_step(seconds)
    expires = -(-(int(time.time()) + seconds) // step) * step
    return f"/media/{path}?expires={expires}&sig={_media_signature(path, expires, secret)}"


def verify_media_signature(path: str, expires: int, signature: str, secret: str) -> bool:
    if expires < time.time():
        return False
    # Bytes, because compare_digest raises TypeError for a str with non-ASCII characters (a 500).
    return hmac.compare_digest(_media_signature(path, expires, secret).encode(), signature.encode())
