from __future__ import annotations

from fastapi.testclient import TestClient

from server.app import create_app
from server.migrate import head_revision
from tests.conftest import free_port


def test_healthz_reports_database_and_broker(client):
    response = client.get("/healthz")
    assert response.status_code == 200
    body = response.json()
    assert body["ok"] is True and body["database"]["ok"] and body["broker"]["ok"]
    assert f"schema revision {head_revision()}" in body["database"]["detail"]


def test_healthz_is_503_when_the_broker_is_down(settings):
    down = settings.model_copy(update={"broker_url": f"redis://127.0.0.1:{free_port()}/0"})
    application = create_app(down)
    with TestClient(application) as test_client:
        response = test_client.get("/healthz")
    application.state.db.dispose()
    assert response.status_code == 503
    assert response.json()["broker"]["ok"] is False and response.json()["database"]["ok"] is True


def test_api_docs_load_without_a_cdn(client):
    page = client.get("/docs")
    assert page.status_code == 200
    assert "cdn." not in page.text and "/static-offline-docs/swagger-ui-bundle.js" in page.text
    assert client.get("/static-offline-docs/swagger-ui-bundle.js").status_code == 200
    schema = client.get("/openapi.json").json()
    assert {"/api/v1/pairs/next", "/api/v1/labels", "/api/v1/trajectories", "/api/v1/batches"} <= set(
        schema["paths"]
    )
