"""create_app(): the API, the labeling pages and the media files of one process."""

from __future__ import annotations

import math
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline

from server.api.deps import ActiveAccounts
from server.api.routes import (
    auth,
    batches,
    exports,
    health,
    iterations,
    labels,
    media,
    pages,
    pairs,
    report_plots,
    reports,
    reward_models,
    trajectories,
    users,
)
from server.artifacts import ArtifactStore, UnsafePathError
from server.config import Settings, get_settings
from server.db.session import Database
from server.services.errors import ServiceError, Throttled

FRONTEND_DIR = Path(__file__).resolve().parent.parent / "frontend"


def json_safe(value: Any) -> Any:
    """``value`` with every NaN or infinite float written as a string ("nan", "inf", "-inf"), so a
    422 that echoes such an input can itself be sent as JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    return value


ROUTERS = (
    auth.router,
    users.router,
    trajectories.router,
    batches.router,
    iterations.router,
    pairs.router,
    labels.router,
    exports.router,
    reports.router,
    report_plots.router,
    reward_models.router,
    media.router,
    health.router,
    pages.router,
)
"""Every router of the service, in the order they are included (pages last: its catch-alls)."""


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        yield
        app.state.db.dispose()

    # The machines are offline: /docs and /redoc load Swagger UI and ReDoc from local files.
    app = FastAPIOffline(
        title="DexPrefs",
        summary="Human preferences for human-like dexterous robot hands",
        version="0.1.0",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.db = Database(settings)
    app.state.active_accounts = ActiveAccounts(settings.account_cache_seconds)
    app.state.store = ArtifactStore(settings.artifacts_dir)
    settings.artifacts_dir.mkdir(parents=True, exist_ok=True)

    @app.exception_handler(ServiceError)
    async def _service_error(_request: Request, exc: ServiceError) -> JSONResponse:
        headers = {"Retry-After": str(exc.retry_after)} if isinstance(exc, Throttled) else None
        return JSONResponse({"detail": exc.message}, status_code=exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _invalid_request(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": json_safe(jsonable_encoder(exc.errors()))}, status_code=422)

    @app.exception_handler(UnsafePathError)
    async def _unsafe_path(_request: Request, exc: UnsafePathError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    for router in ROUTERS:
        app.include_router(router)
    app.mount("/static", StaticFiles(directory=FRONTEND_DIR / "static"), name="static")
    return app
