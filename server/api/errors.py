"""The exception handlers: every refusal of the app is an ``ErrorResponse`` (server/schemas/errors.py)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from fastapi import FastAPI, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException
from starlette.routing import BaseRoute, Match, Route

from server.artifacts import UnsafePathError
from server.schemas.errors import ErrorResponse, FieldError, validation_detail
from server.services.errors import ServiceError, Throttled

# Statuses whose answer has no body (RFC 9110): sent bare, as FastAPI's own handler does.
BODILESS = frozenset({204, 205, 304})


def error_response(
    status_code: int,
    detail: str,
    errors: Iterable[FieldError] = (),
    headers: Mapping[str, str] | None = None,
) -> JSONResponse:
    body = ErrorResponse(detail=detail, errors=list(errors))
    return JSONResponse(body.model_dump(mode="json"), status_code=status_code, headers=headers)


def field_errors(exc: RequestValidationError) -> list[FieldError]:
    """The problems of a failed validation, without the inputs they echo (a NaN or a 10k-character
    string sent back is no help, and a NaN is not JSON)."""
    return [
        FieldError(
            loc=[part if isinstance(part, int) else str(part) for part in error["loc"]],
            msg=str(error["msg"]),
            type=str(error["type"]),
        )
        for error in exc.errors()
    ]


def allowed_methods(routes: Sequence[BaseRoute], request: Request) -> list[str]:
    """Every method that one of ``routes`` serves at the request's path.

    Starlette answers 405 with the ``Allow`` of the first route whose path matched, and GET and
    POST on one path are two routes here, so its header would leave one of them out.
    """
    methods: set[str] = set()
    for route in routes:
        if isinstance(route, Route) and route.methods and route.matches(request.scope)[0] != Match.NONE:
            methods |= route.methods
    return sorted(methods)


def add_error_handlers(app: FastAPI, routes: Sequence[BaseRoute]) -> None:
    """Answer every error with an ``ErrorResponse``; ``routes`` are the app's routes, for the
    ``Allow`` of a 405 (an included router's routes are not listed in ``app.routes``)."""

    @app.exception_handler(ServiceError)
    async def _service_error(_request: Request, exc: ServiceError) -> Response:
        headers = {"Retry-After": str(exc.retry_after)} if isinstance(exc, Throttled) else None
        return error_response(exc.status_code, exc.message, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _invalid_request(_request: Request, exc: RequestValidationError) -> Response:
        errors = field_errors(exc)
        return error_response(status.HTTP_422_UNPROCESSABLE_CONTENT, validation_detail(errors), errors)

    @app.exception_handler(UnsafePathError)
    async def _unsafe_path(_request: Request, exc: UnsafePathError) -> Response:
        return error_response(status.HTTP_404_NOT_FOUND, str(exc))

    @app.exception_handler(HTTPException)
    async def _http_error(request: Request, exc: HTTPException) -> Response:
        headers = dict(exc.headers or {})
        if exc.status_code == status.HTTP_405_METHOD_NOT_ALLOWED:
            headers["Allow"] = ", ".join(allowed_methods(routes, request))
        if exc.status_code in BODILESS:
            return Response(status_code=exc.status_code, headers=headers)
        detail = str(exc.detail)
        if exc.status_code == status.HTTP_400_BAD_REQUEST and exc.__cause__ is not None:
            # FastAPI's "There was an error parsing the body" does not say what is wrong with it.
            detail = f"body: could not be parsed ({exc.__cause__.__class__.__name__}: {exc.__cause__})"[:300]
        return error_response(exc.status_code, detail, headers=headers)

    @app.exception_handler(Exception)
    async def _unexpected(_request: Request, _exc: Exception) -> Response:
        # Starlette re-raises the exception after this answer is sent, so the server still logs it.
        return error_response(status.HTTP_500_INTERNAL_SERVER_ERROR, "internal server error")
