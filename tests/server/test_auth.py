from __future__ import annotations

from server.db.models import User
from server.security import create_access_token


def test_token_for_right_password_and_401_for_wrong(client, make_user):
    account = make_user("labeler", username="ana")
    ok = client.post("/api/v1/auth/token", data={"username": "ana", "password": account.password})
    assert ok.status_code == 200 and ok.json()["token_type"] == "bearer"
    me = client.get("/api/v1/users/me", headers={"Authorization": f"Bearer {ok.json()['access_token']}"})
    assert me.json() == {"id": account.id, "username": "ana", "role": "labeler", "active": True}
    bad = client.post("/api/v1/auth/token", data={"username": "ana", "password": "not-it-at-all"})
    assert bad.status_code == 401 and "wrong username or password" in bad.json()["detail"]
    nobody = client.post("/api/v1/auth/token", data={"username": "ghost", "password": "whatever-1"})
    assert nobody.status_code == 401


def test_password_is_stored_hashed(db, make_user):
    account = make_user("labeler")
    with db.session() as session:
        stored = session.get(User, account.id).password_hash
    assert account.password not in stored and stored.startswith("$argon2")


def test_admin_routes_refuse_anonymous_401_and_labelers_403(client, make_user):
    labeler = make_user("labeler")
    body = {"username": "new-user", "password": "password-123", "role": "labeler"}
    assert client.post("/api/v1/users", json=body).status_code == 401
    forbidden = client.post("/api/v1/users", json=body, headers=labeler.headers)
    assert forbidden.status_code == 403 and forbidden.json()["detail"] == "admins only"
    assert (
        client.post(
            "/api/v1/batches", json={"purpose": "train", "pairs": [[1, 2]]}, headers=labeler.headers
        ).status_code
        == 403
    )
    assert client.get("/api/v1/exports/preferences", headers=labeler.headers).status_code == 403


def test_garbage_and_expired_tokens_are_401(client, make_user, settings):
    account = make_user("admin")
    assert client.get("/api/v1/users/me", headers={"Authorization": "Bearer not.a.token"}).status_code == 401
    expired, _ = create_access_token(account.id, settings.secret_key, minutes=-1)
    assert client.get("/api/v1/users/me", headers={"Authorization": f"Bearer {expired}"}).status_code == 401
    forged, _ = create_access_token(account.id, "another-secret-" + "x" * 30, minutes=5)
    assert client.get("/api/v1/users/me", headers={"Authorization": f"Bearer {forged}"}).status_code == 401


def test_deactivated_user_loses_access(client, db, make_user):
    account = make_user("labeler")
    with db.session() as session:
        session.get(User, account.id).active = False
        session.commit()
    assert client.get("/api/v1/users/me", headers=account.headers).status_code == 401


def test_page_login_sets_a_session_cookie_that_the_api_accepts(client, make_user):
    account = make_user("labeler", username="bea")
    page = client.get("/label", follow_redirects=False)
    assert page.status_code == 303 and page.headers["location"].startswith("/login")
    wrong = client.post("/login", data={"username": "bea", "password": "nope-nope"}, follow_redirects=False)
    assert wrong.status_code == 401 and "Wrong username or password" in wrong.text
    ok = client.post(
        "/login",
        data={"username": "bea", "password": account.password, "next": "//evil.example"},
        follow_redirects=False,
    )
    assert ok.status_code == 303 and ok.headers["location"] == "/label"
    cookie = ok.cookies.get("dexprefs_session")
    assert cookie and "httponly" in ok.headers["set-cookie"].lower()
    client.cookies.set("dexprefs_session", cookie)
    assert client.get("/api/v1/users/me").json()["username"] == "bea"
    label_page = client.get("/label")
    assert label_page.status_code == 200 and 'id="answer-left"' in label_page.text
    client.post("/logout")
    client.cookies.clear()
    assert client.get("/api/v1/users/me").status_code == 401


def test_an_unknown_name_costs_the_same_argon2_check_as_a_wrong_password(client, make_user, monkeypatch):
    import statistics
    import time

    from server import security

    make_user("labeler", username="known-name")
    checks: list[str] = []
    real = security._hasher

    class CountingHasher:
        def hash(self, password: str) -> str:
            return real.hash(password)

        def verify(self, password_hash: str, password: str) -> bool:
            checks.append(password_hash[:9])
            return real.verify(password_hash, password)

    monkeypatch.setattr(security, "_hasher", CountingHasher())

    def login_seconds(name: str) -> float:
        start = time.perf_counter()
        response = client.post("/api/v1/auth/token", data={"username": name, "password": "wrong-password"})
        assert response.status_code == 401
        return time.perf_counter() - start

    login_seconds("known-name")  # warm-up: builds the unknown-user hash once as well
    login_seconds("no-such-name")
    checks.clear()
    known = [login_seconds("known-name") for _ in range(5)]
    unknown = [login_seconds("no-such-name") for _ in range(5)]
    # Every attempt ran exactly one argon2 verification with the same parameters ($argon2id).
    assert checks == ["$argon2id"] * 10
    # Loose timing bound, so a loaded CI machine cannot flake it: before, the unknown name was ~50x faster.
    assert 0.5 < statistics.median(unknown) / statistics.median(known) < 2.0


def test_ten_wrong_passwords_lock_the_name_with_429_and_retry_after(client, make_user, app, monkeypatch):
    from datetime import timedelta

    from server.db.base import utcnow

    # The limiter's clock stands still until the test moves it: on a loaded machine eleven argon2
    # checks can outlast a short real lockout.
    clock = [utcnow()]
    monkeypatch.setattr("server.services.users.utcnow", lambda: clock[0])
    app.state.settings.login_lockout_seconds = 60
    account = make_user("labeler", username="target")
    other = make_user("labeler", username="bystander")

    def attempt(name: str, password: str):
        return client.post("/api/v1/auth/token", data={"username": name, "password": password})

    assert [attempt("target", f"wrong-{i}").status_code for i in range(10)] == [401] * 10
    locked = attempt("target", account.password)  # the right password too, while locked
    assert locked.status_code == 429 and int(locked.headers["Retry-After"]) == 60
    assert "too many failed logins" in locked.json()["detail"]
    assert attempt("bystander", other.password).status_code == 200  # other names are not affected
    admin = make_user("admin")
    report = client.get("/api/v1/reports/labelers", headers=admin.headers).json()
    assert [a["username"] for a in report["locked_accounts"]] == ["target"]
    assert (
        "Locked after too many wrong passwords" in client.get("/admin/labelers", headers=admin.headers).text
    )
    page = client.post(
        "/login", data={"username": "target", "password": account.password}, follow_redirects=False
    )
    assert page.status_code == 429 and "Too many failed logins" in page.text
    clock[0] += timedelta(seconds=59)
    assert attempt("target", account.password).headers["Retry-After"] == "1"
    clock[0] += timedelta(seconds=1.5)
    assert attempt("target", account.password).status_code == 200  # the lockout ends


def test_a_success_clears_the_names_count_and_an_address_has_its_own_limit(client, make_user, app):
    account = make_user("labeler", username="typo-prone")
    for _ in range(2):
        for i in range(9):
            client.post("/api/v1/auth/token", data={"username": "typo-prone", "password": f"oops-{i}"})
        ok = client.post("/api/v1/auth/token", data={"username": "typo-prone", "password": account.password})
        assert ok.status_code == 200  # 9 + success + 9: never 10 in a row
    app.state.settings.login_failures_per_ip = 22  # 18 failures so far from this test client
    for name in ("ghost-1", "ghost-2", "ghost-3", "ghost-4"):
        client.post("/api/v1/auth/token", data={"username": name, "password": "whatever-1"})
    refused = client.post("/api/v1/auth/token", data={"username": "typo-prone", "password": account.password})
    assert refused.status_code == 429 and "Retry-After" in refused.headers
