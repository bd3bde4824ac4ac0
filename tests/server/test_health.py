from __future__ import annotations

from fastapi.testclient import TestClient

from server.app import create_app
from server.migrate import head_revision
from tests.conftest import free_port


def test_healthz_reports_database_broker_and_result_backend(client):
    response = client.get("/healthz")
    assert response.status_code == 200
    body = response.json()
    assert body["ok"] is True and body["database"]["ok"] and body["broker"]["ok"]
    assert body["result_backend"] == {"ok": True, "detail": "cache+memory reachable"}
    assert f"schema revision {head_revision()}" in body["database"]["detail"]


def _health_with(settings, **changes) -> tuple[int, dict]:
    application = create_app(settings.model_copy(update=changes))
    with TestClient(application) as test_client:
        response = test_client.get("/healthz")
    application.state.db.dispose()
    return response.status_code, response.json()


def test_healthz_reads_a_sqlite_result_backend(settings, tmp_path):
    status, body = _health_with(settings, result_backend=f"db+sqlite:///{tmp_path / 'results.db'}")
    assert status == 200 and body["result_backend"] == {"ok": True, "detail": "db+sqlite reachable"}


def test_healthz_is_503_when_the_result_backend_cannot_be_opened(settings, tmp_path):
    # The failure of issue 16: a SQLite result backend in a folder that does not exist.
    missing = tmp_path / "no-such-folder" / "results.db"
    status, body = _health_with(settings, result_backend=f"db+sqlite:///{missing}")
    assert status == 503 and body["ok"] is False
    assert body["result_backend"]["ok"] is False
    assert "unable to open database file" in body["result_backend"]["detail"]
    assert body["database"]["ok"] is True and body["broker"]["ok"] is True


def test_healthz_is_503_when_a_redis_result_backend_is_down(settings):
    status, body = _health_with(settings, result_backend=f"redis://127.0.0.1:{free_port()}/0")
    assert status == 503 and body["result_backend"]["ok"] is False
    assert body["result_backend"]["detail"].startswith("redis: ")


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
