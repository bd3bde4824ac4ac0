"""Every refusal has one shape, ``ErrorResponse``, and every route declares the ones it gives."""

from __future__ import annotations

import pytest
from fastapi import APIRouter
from fastapi.testclient import TestClient

from server.schemas.errors import ErrorResponse

ERROR_REF = "#/components/schemas/ErrorResponse"


def _operations(document: dict) -> list[tuple[str, dict]]:
    return [
        (f"{method.upper()} {path}", operation)
        for path, item in document["paths"].items()
        for method, operation in item.items()
    ]


def test_every_operation_declares_its_errors_with_the_one_shape(app):
    document = app.openapi()
    assert "HTTPValidationError" not in document["components"]["schemas"]
    operations = _operations(document)
    assert len(operations) >= 29, [name for name, _ in operations]
    for name, operation in operations:
        declared = operation["responses"]
        if operation.get("security"):
            assert "401" in declared, name
        if operation.get("parameters") or operation.get("requestBody"):
            assert "422" in declared, name
        if operation.get("requestBody"):
            assert "400" in declared, name  # a body that cannot be parsed at all
        for code, response in declared.items():
            if int(code) < 400 or name == "GET /healthz":
                continue
            schema = response["content"]["application/json"]["schema"]
            assert schema == {"$ref": ERROR_REF}, (name, code, schema)
    assert document["paths"]["/healthz"]["get"]["responses"]["503"]["content"]["application/json"][
        "schema"
    ] == {"$ref": "#/components/schemas/Health"}
    throttled = document["paths"]["/api/v1/auth/token"]["post"]["responses"]["429"]
    assert "Retry-After" in throttled["headers"]


def _shape(response) -> ErrorResponse:
    assert response.headers["content-type"] == "application/json", response.text
    return ErrorResponse.model_validate(response.json())


def test_a_validation_error_names_each_field_in_detail_and_lists_it(client, admin):
    body = {"purpose": "train", "pairs": [[1, 0]], "labels_per_pair": 99}
    response = client.post("/api/v1/batches", headers=admin.headers, json=body)
    assert response.status_code == 422
    error = _shape(response)
    assert "body.pairs.0.1: Input should be greater than or equal to 1" in error.detail
    assert "body.labels_per_pair: Input should be less than or equal to 50" in error.detail
    assert [e.loc for e in error.errors] == [["body", "pairs", 0, 1], ["body", "labels_per_pair"]]
    assert "input" not in response.text  # the inputs are not echoed (a NaN would not be JSON)


def test_service_refusals_auth_and_unknown_paths_share_the_shape(client, admin, make_user):
    labeler = make_user("labeler")
    answers = {
        401: client.get("/api/v1/users/me"),
        403: client.get("/api/v1/iterations", headers=labeler.headers),
        404: client.get("/api/v1/iterations/5", headers=admin.headers),
        409: client.post(
            "/api/v1/users", headers=admin.headers, json={"username": admin.username, "password": "x" * 8}
        ),
        422: client.post(
            "/api/v1/batches", headers=admin.headers, json={"purpose": "train", "pairs": [[1, 1]]}
        ),
    }
    for status, response in answers.items():
        assert response.status_code == status, response.text
        assert _shape(response).errors == []
    assert answers[401].headers["WWW-Authenticate"] == "Bearer"
    assert "iteration 5 does not exist" in answers[404].json()["detail"]
    unknown = client.get("/api/v1/no-such-route", headers=admin.headers)
    assert unknown.status_code == 404 and _shape(unknown).detail == "Not Found"
    media = client.get("/media/%2e%2e/secret", headers=admin.headers)
    assert media.status_code == 404 and _shape(media).detail


def test_a_wrong_method_gets_405_with_every_method_of_the_path_in_allow(client, admin):
    response = client.request("OPTIONS", "/api/v1/iterations", headers=admin.headers)
    assert response.status_code == 405 and _shape(response).detail == "Method Not Allowed"
    assert response.headers["Allow"] == "GET, POST"


def test_a_body_that_is_not_utf8_gets_400_saying_why(client, admin):
    response = client.post(
        "/api/v1/batches",
        headers={**admin.headers, "Content-Type": "application/json"},
        content=b"\x80{}",
    )
    assert response.status_code == 400
    assert _shape(response).detail.startswith("body: could not be parsed (UnicodeDecodeError: 'utf-8' codec")


def test_too_many_failed_logins_get_429_with_retry_after(client, settings, make_user):
    labeler = make_user("labeler")
    for _ in range(settings.login_failures_per_user):
        client.post("/api/v1/auth/token", data={"username": labeler.username, "password": "wrong-password"})
    locked = client.post("/api/v1/auth/token", data={"username": labeler.username, "password": "wrong"})
    assert locked.status_code == 429 and int(locked.headers["Retry-After"]) > 0
    assert "too many failed logins" in _shape(locked).detail


def test_an_upload_over_the_limit_gets_413_naming_the_file(settings):
    from server.app import create_app
    from server.db.models import Role
    from server.db.session import Database
    from server.services.users import create_user

    with Database(settings).session() as session:
        create_user(session, "root", "password-123", Role.admin)
    app = create_app(settings.model_copy(update={"max_upload_mb": 1}))
    with TestClient(app) as client:
        token = client.post("/api/v1/auth/token", data={"username": "root", "password": "password-123"})
        headers = {"Authorization": f"Bearer {token.json()['access_token']}"}
        files = {"arrays": ("arrays.npz", b"\0" * ((1 << 20) + 1), "application/octet-stream")}
        response = client.post(
            "/api/v1/trajectories", headers=headers, data={"task": "HandOver"}, files=files
        )
    assert response.status_code == 413
    assert _shape(response).detail == "arrays: larger than the 1 MB upload limit"


def test_an_unexpected_exception_is_a_500_in_the_same_shape(app):
    router = APIRouter()

    @router.get("/api/v1/test-crash")
    def crash() -> None:
        raise RuntimeError("boom")

    app.include_router(router)
    with TestClient(app, raise_server_exceptions=False) as client:
        response = client.get("/api/v1/test-crash")
    assert response.status_code == 500
    assert _shape(response).detail == "internal server error" and "boom" not in response.text


@pytest.mark.parametrize("task", ["", "Hand Over", "x" * 65, "HandOver\n"])
def test_an_upload_with_a_bad_task_name_gets_422_naming_it(client, admin, task):
    files = {"arrays": ("arrays.npz", b"not checked: the task is refused first", "application/octet-stream")}
    response = client.post("/api/v1/trajectories", headers=admin.headers, data={"task": task}, files=files)
    assert response.status_code == 422 and "body.task" in _shape(response).detail, response.text
