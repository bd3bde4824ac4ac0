"""The one shape of every error response, and the ``responses=`` that routes declare with it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import BaseModel, ConfigDict


class FieldError(BaseModel):
    """One problem found by request validation."""

    model_config = ConfigDict(use_attribute_docstrings=True)

    loc: list[str | int]
    """Where: the part of the request (``body``, ``query``, ``path``, ``header``, ``cookie``), then
    field names and list indices, e.g. ``["body", "pairs", 0, 1]``."""
    msg: str
    """What is wrong, e.g. ``Input should be greater than or equal to 1``."""
    type: str
    """pydantic's error type, e.g. ``missing``, ``greater_than_equal``, ``value_error``."""


class ErrorResponse(BaseModel):
    """The body of every 4xx and 5xx answer of the API (except ``/healthz``'s 503, a ``Health``)."""

    model_config = ConfigDict(use_attribute_docstrings=True)

    detail: str
    """What is wrong, in one line that names the field; for a request that fails validation, its
    problems as ``loc: msg`` joined by ``; ``."""
    errors: list[FieldError]
    """Request validation (422): each problem apart, for programs; empty for every other error."""


ERROR_DESCRIPTIONS: dict[int, str] = {
    400: "The body could not be parsed (a malformed multipart upload).",
    401: "Not authenticated, or the credentials are wrong.",
    403: "Authenticated, but not allowed: the route is for admins, or a media signature is invalid.",
    404: "The resource, or one it names, does not exist (or is not visible to the caller).",
    409: "The request conflicts with the resource's state (the detail says which).",
    413: "An uploaded file is larger than the upload limit.",
    422: "The request is invalid: ``detail`` names each field; ``errors`` lists them for programs.",
    429: "Too many failed logins: wait ``Retry-After`` seconds.",
    503: "A service the request needs is unavailable.",
}

RETRY_AFTER_HEADER = {
    "Retry-After": {
        "description": "Seconds until the next attempt is allowed.",
        "schema": {"type": "integer"},
    }
}


def error_responses(*codes: int, descriptions: Mapping[int, str] | None = None) -> dict[Any, dict[str, Any]]:
    """``responses=`` for a route or router: each status in ``codes`` answered with an
    ``ErrorResponse``, described by ``descriptions`` or else by ``ERROR_DESCRIPTIONS``. Keyed by
    ``Any`` so that a route's own ``{200: ...} | error_responses(...)`` type-checks."""
    descriptions = descriptions or {}
    return {code: _declared(code, descriptions.get(code, ERROR_DESCRIPTIONS[code])) for code in codes}


def _declared(code: int, description: str) -> dict[str, Any]:
    declared: dict[str, Any] = {"model": ErrorResponse, "description": description}
    if code == 429:
        declared["headers"] = RETRY_AFTER_HEADER
    return declared


def validation_detail(errors: Sequence[FieldError], shown: int = 10) -> str:
    """``ErrorResponse.detail`` of a failed validation: the first ``shown`` problems as
    ``body.field.0: message``, and how many more there are."""
    parts = [f"{'.'.join(str(part) for part in error.loc)}: {error.msg}" for error in errors[:shown]]
    if len(errors) > shown:
        parts.append(f"and {len(errors) - shown} more")
    return "; ".join(parts) or "the request is invalid"
