from __future__ import annotations


def test_admin_creates_a_user_who_can_log_in(client, admin):
    response = client.post(
        "/api/v1/users",
        headers=admin.headers,
        json={"username": "cai", "password": "password-123", "role": "labeler"},
    )
    assert response.status_code == 201
    body = response.json()
    assert body["username"] == "cai" and body["role"] == "labeler" and isinstance(body["id"], int)
    token = client.post("/api/v1/auth/token", data={"username": "cai", "password": "password-123"})
    assert token.status_code == 200


def test_duplicate_name_is_409_and_changes_nothing(client, admin):
    body = {"username": "dup", "password": "password-123", "role": "admin"}
    assert client.post("/api/v1/users", headers=admin.headers, json=body).status_code == 201
    again = client.post("/api/v1/users", headers=admin.headers, json=body | {"password": "other-pass-9"})
    assert again.status_code == 409 and "already exists" in again.json()["detail"]
    assert (
        client.post("/api/v1/auth/token", data={"username": "dup", "password": "password-123"}).status_code
        == 200
    )


def test_invalid_user_bodies_are_422(client, admin):
    for body, field in (
        ({"username": "x", "password": "short", "role": "labeler"}, "password"),
        ({"username": "ok-name", "password": "password-123", "role": "boss"}, "role"),
        ({"username": "bad name!", "password": "password-123", "role": "labeler"}, "username"),
    ):
        response = client.post("/api/v1/users", headers=admin.headers, json=body)
        assert response.status_code == 422
        assert field in str(response.json()["detail"])


def test_a_profile_with_non_finite_numbers_gets_a_422_that_is_json(client, admin):
    for raw in ('{"teacher": {"beta": NaN}}', '{"teacher": {"beta": 1e400}}', '{"eps": -Infinity}'):
        body = (
            '{"username": "nan-user", "password": "password-123", "role": "labeler", "profile": ' + raw + "}"
        )
        response = client.post(
            "/api/v1/users", headers={**admin.headers, "Content-Type": "application/json"}, content=body
        )
        assert response.status_code == 422, response.text
        assert "profile" in str(response.json()["detail"])
    login = client.post("/api/v1/auth/token", data={"username": "nan-user", "password": "password-123"})
    assert login.status_code == 401  # nothing was stored
