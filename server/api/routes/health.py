from __future__ import annotations

from fastapi import APIRouter, Response, status

from server.api.deps import DatabaseDep, SettingsDep
from server.broker import broker_status, result_backend_status
from server.repositories import health as health_repo
from server.schemas.health import ComponentHealth, Health

router = APIRouter(tags=["health"])


@router.get(
    "/healthz",
    response_model=Health,
    responses={503: {"model": Health, "description": "A component is down (the same body, ok false)."}},
)
def healthz(db: DatabaseDep, settings: SettingsDep, response: Response):
    """Database, broker and result-backend reachability; 503 when any of them is down."""
    try:
        with db.engine.connect() as connection:
            revision = health_repo.schema_revision(connection)
        database = ComponentHealth(ok=True, detail=f"{db.engine.dialect.name}, schema revision {revision}")
    except Exception as exc:  # noqa: BLE001  (any failure is reported, not raised)
        database = ComponentHealth(ok=False, detail=f"{exc.__class__.__name__}: {exc}"[:300])
    broker_ok, broker_detail = broker_status(settings.broker_url)
    results_ok, results_detail = result_backend_status(settings.result_backend)
    health = Health(
        ok=database.ok and broker_ok and results_ok,
        database=database,
        broker=ComponentHealth(ok=broker_ok, detail=broker_detail),
        result_backend=ComponentHealth(ok=results_ok, detail=results_detail),
    )
    if not health.ok:
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
    return health
