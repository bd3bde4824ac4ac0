"""create_app(): the API, the labeling pages and the media files of one process."""

from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline

from server.api.deps import ActiveAccounts
from server.api.errors import add_error_handlers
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
from server.artifacts import ArtifactStore
from server.config import Settings, get_settings
from server.db.session import Database

FRONTEND_DIR = Path(__file__).resolve().parent.parent / "frontend"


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

    add_error_handlers(app, [*app.routes, *(route for router in ROUTERS for route in router.routes)])
    for router in ROUTERS:
        app.include_router(router)
    app.mount("/static", StaticFiles(directory=FRONTEND_DIR / "static"), name="static")
    return app
