"""The labeler's side of the REST API, as a synthetic teacher uses it (the browser page's calls).

Only HTTP: ``POST /api/v1/auth/token``, ``GET /api/v1/pairs/next``,
``GET /api/v1/trajectories/{id}/arrays``, ``DELETE /api/v1/pairs/{id}/lease``,
``POST /api/v1/labels``, ``GET /api/v1/users/me``; and, for accounts, the admin's
``POST /api/v1/users``. Any ``httpx.Client`` may carry it (tests pass FastAPI's TestClient).
"""

from __future__ import annotations

import io
import time
from typing import Any

import httpx
import numpy as np

from dexprefs.teachers.noise import Teacher

DEFAULT_SERVER = "http://127.0.0.1:8000"
TRANSPORT_RETRIES = 2
ARRAY_KEYS = ("joint_pos", "actions", "reward", "success")


class ApiError(Exception):
    """A response the teacher cannot go on from (or no response at all: ``status`` 0)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(f"{status}: {message}" if status else message)
        self.status = status
        self.message = message


def _detail(response: httpx.Response) -> str:
    try:
        detail = response.json().get("detail")
    except (ValueError, AttributeError):
        detail = None
    if isinstance(detail, list) and detail and isinstance(detail[0], dict):
        first = detail[0]
        return f"{'.'.join(str(p) for p in first.get('loc', []))}: {first.get('msg', '')}"
    if detail:
        return str(detail)
    return response.text.strip().splitlines()[0] if response.text.strip() else response.reason_phrase


class TeacherClient:
    """One account's session: logs in and re-logs in once when its token is refused (401)."""

    def __init__(
        self, base_url: str = DEFAULT_SERVER, *, http: httpx.Client | None = None, timeout: float = 30.0
    ):
        self._own = http is None
        self.http = http if http is not None else httpx.Client(base_url=base_url.rstrip("/"), timeout=timeout)
        self._credentials: tuple[str, str] | None = None
        self._headers: dict[str, str] = {}
        self.retry_after: int | None = None
        """The last empty answer's ``Retry-After`` (seconds): other labelers hold pairs this account
        may still get. None after a pair, or after an empty answer without it."""

    def close(self) -> None:
        if self._own:
            self.http.close()

    def __enter__(self) -> TeacherClient:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ plumbing
    def _send(self, method: str, url: str, **kwargs: Any) -> httpx.Response:
        """One request; transport errors are retried (every call here is safe to repeat)."""
        for attempt in range(TRANSPORT_RETRIES + 1):
            try:
                return self.http.request(method, url, **kwargs)
            except httpx.TransportError as exc:
                if attempt == TRANSPORT_RETRIES:
                    raise ApiError(0, f"{method} {url}: {exc.__class__.__name__}: {exc}") from None
                time.sleep(0.5 * (attempt + 1))
        raise AssertionError("unreachable")

    def _call(self, method: str, url: str, **kwargs: Any) -> httpx.Response:
        response = self._send(method, url, headers=self._headers, **kwargs)
        if response.status_code == 401 and self._credentials is not None:
            self.login(*self._credentials)
            response = self._send(method, url, headers=self._headers, **kwargs)
        return response

    # ------------------------------------------------------------------ calls
    def login(self, username: str, password: str) -> str:
        """Log in (``POST /auth/token``); raises ApiError(401) for a wrong name or password."""
        response = self._send("POST", "/api/v1/auth/token", data={"username": username, "password": password})
        if response.status_code != 200:
            raise ApiError(response.status_code, f"login as {username!r} failed: {_detail(response)}")
        token = response.json()["access_token"]
        self._credentials = (username, password)
        self._headers = {"Authorization": f"Bearer {token}"}
        return token

    def me(self) -> dict[str, Any]:
        response = self._call("GET", "/api/v1/users/me")
        if response.status_code != 200:
            raise ApiError(response.status_code, _detail(response))
        return response.json()

    def next_pair(self, exclude: list[int] | tuple[int, ...] = ()) -> dict[str, Any] | None:
        """The leased pair (``pair_id``, ``task``, ``left``, ``right``, ``lease_expires_at``) or None
        (204; `retry_after` then says whether to ask again)."""
        response = self._call("GET", "/api/v1/pairs/next", params={"exclude": list(exclude)[:4]})
        self.retry_after = None
        if response.status_code == 204:
            header = response.headers.get("Retry-After")
            self.retry_after = int(header) if header is not None and header.isdigit() else None
            return None
        if response.status_code != 200:
            raise ApiError(response.status_code, f"next pair: {_detail(response)}")
        return response.json()

    def arrays(self, trajectory_id: int) -> dict[str, np.ndarray]:
        """The trajectory's ``.npz`` (allowed for the two trajectories of the held pair)."""
        response = self._call("GET", f"/api/v1/trajectories/{trajectory_id}/arrays")
        if response.status_code != 200:
            raise ApiError(response.status_code, f"arrays of trajectory {trajectory_id}: {_detail(response)}")
        try:
            with np.load(io.BytesIO(response.content), allow_pickle=False) as npz:
                return {key: npz[key] for key in npz.files}
        except (ValueError, OSError) as exc:
            raise ApiError(200, f"arrays of trajectory {trajectory_id} are not a valid .npz: {exc}") from None

    def release(self, pair_id: int) -> None:
        """Hand a held pair back (``DELETE /pairs/{id}/lease``)."""
        response = self._call("DELETE", f"/api/v1/pairs/{pair_id}/lease")
        if response.status_code not in (200, 204):
            raise ApiError(response.status_code, f"release pair {pair_id}: {_detail(response)}")

    def post_label(
        self, pair_id: int, choice: str, client_token: str, watch_ms: int | None = None
    ) -> tuple[int, dict[str, Any] | str]:
        """``(status, body)``: 201 stored, 200 the same token again, 409 lease gone (body: reason)."""
        body: dict[str, Any] = {"pair_id": pair_id, "choice": choice, "client_token": client_token}
        if watch_ms is not None:
            body["watch_ms"] = int(watch_ms)
        response = self._call("POST", "/api/v1/labels", json=body)
        if response.status_code in (200, 201):
            return response.status_code, response.json()
        return response.status_code, _detail(response)


def login(base_url: str, username: str, password: str, *, http: httpx.Client | None = None) -> str:
    """A bearer token for any account (e.g. the admin who creates teacher accounts)."""
    with TeacherClient(base_url, http=http) as client:
        return client.login(username, password)


def create_teacher_account(
    base_url: str,
    admin_token: str,
    username: str,
    password: str,
    teacher: Teacher,
    *,
    http: httpx.Client | None = None,
) -> bool:
    """Create a labeler whose ``profile`` is ``{"teacher": teacher.to_profile()}`` (admin API).

    Returns True when created, False when the name exists (409; the existing account is left as
    it is: `run_teacher` checks its stored parameters). Raises ApiError otherwise.
    """
    body = {
        "username": username,
        "password": password,
        "role": "labeler",
        "profile": {"teacher": teacher.to_profile()},
    }
    with TeacherClient(base_url, http=http) as client:
        response = client._send(
            "POST", "/api/v1/users", json=body, headers={"Authorization": f"Bearer {admin_token}"}
        )
    if response.status_code == 201:
        return True
    if response.status_code == 409:
        return False
    raise ApiError(response.status_code, f"creating {username!r}: {_detail(response)}")
