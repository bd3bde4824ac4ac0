"""Shared fixtures. Every test database is built by running the Alembic migrations.

SQLite by default; PostgreSQL when ``DEXPREFS_TEST_DATABASE_URL`` names a server (``make test``
runs the database tests a second time that way). Isolation: on SQLite each test gets its own copy
of a migrated file; on PostgreSQL each test session gets its own database, truncated after every
test.
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import av
import numpy as np
import pytest
from sqlalchemy import create_engine, text

from dexprefs import services
from dexprefs.services import free_port

if TYPE_CHECKING:
    from server.config import Settings

ROOT = Path(__file__).resolve().parent.parent
PG_URL = os.environ.get("DEXPREFS_TEST_DATABASE_URL")
BROKER_URL = os.environ.get("DEXPREFS_TEST_BROKER_URL", "memory://")
TEST_SECRET = "test-secret-" + "s" * 40


def model_tables() -> list[str]:
    """Every table of the models, children first: what a PostgreSQL test truncates afterwards
    (taken from the metadata, so a new table cannot be left holding one test's rows)."""
    import server.db.models  # noqa: F401  (registers the tables)
    from server.db.base import Base

    return [table.name for table in reversed(Base.metadata.sorted_tables)]


def h264_clip(frames: int, fps: int = 30, size: tuple[int, int] = (160, 120), seed: int = 0) -> bytes:
    """A small H.264 MP4 (yuv420p, faststart) whose frames differ, so playback is visible."""
    rng = np.random.default_rng(seed)
    base = rng.integers(40, 200, 3)
    # faststart rewrites the file to put the index first, so it needs a real file, not a buffer.
    path = Path(tempfile.mkdtemp()) / "clip.mp4"
    with av.open(str(path), mode="w", options={"movflags": "+faststart"}) as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        bar = max(size[0] // 8, 2)
        for i in range(frames):
            image = np.zeros((size[1], size[0], 3), np.uint8)
            image[:] = base
            x = int(i / max(frames - 1, 1) * (size[0] - bar))
            image[size[1] // 3 : 2 * size[1] // 3, x : x + bar] = 255
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    data = path.read_bytes()
    shutil.rmtree(path.parent)
    return data


@lru_cache(maxsize=64)
def mp4_clip(frames: int = 12, fps: int = 30) -> bytes:
    """A tiny real H.264 MP4 of ``frames`` frames, what an upload of H = ``frames`` steps needs
    (the upload route probes videos with PyAV); cached, as many tests upload the same length."""
    return h264_clip(frames, fps, size=(32, 24))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if "database_url" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.db)


@pytest.fixture(scope="session")
def _migrated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    from server.migrate import upgrade

    if PG_URL:
        from server.repositories.databases import scratch_postgres_database

        with scratch_postgres_database(PG_URL, "dexprefs_test") as url:
            upgrade(url)
            yield url
    else:
        template = tmp_path_factory.mktemp("db") / "template.sqlite"
        upgrade(f"sqlite:///{template}")
        yield str(template)


@pytest.fixture
def database_url(_migrated: str, tmp_path: Path) -> Iterator[str]:
    if PG_URL:
        yield _migrated
        engine = create_engine(_migrated)
        with engine.begin() as connection:
            connection.execute(text(f"TRUNCATE {', '.join(model_tables())} RESTART IDENTITY CASCADE"))
        engine.dispose()
    else:
        path = tmp_path / "dexprefs.sqlite"
        shutil.copy(_migrated, path)
        yield f"sqlite:///{path}"


@pytest.fixture
def settings(database_url: str, tmp_path: Path):
    from server.config import Settings

    return Settings(
        environment="test",
        database_url=database_url,
        broker_url=BROKER_URL,
        result_backend="cache+memory://",
        artifacts_dir=tmp_path / "artifacts",
        secret_key=TEST_SECRET,
        lease_seconds=600,
        labels_per_pair=1,
        repeat_fraction=0.0,
    )


@pytest.fixture
def app(settings):
    from server.app import create_app

    application = create_app(settings)
    yield application
    application.state.db.dispose()


@pytest.fixture
def db(app):
    return app.state.db


@pytest.fixture
def client(app):
    from fastapi.testclient import TestClient

    with TestClient(app) as test_client:
        yield test_client


@dataclass
class Account:
    id: int
    username: str
    password: str
    headers: dict[str, str]


@pytest.fixture
def make_user(db, client) -> Callable[..., Account]:
    from server.db.models import Role
    from server.services.users import create_user

    def make(role: str = "labeler", username: str | None = None, password: str = "password-123") -> Account:
        name = username or f"{role}-{uuid.uuid4().hex[:8]}"
        with db.session() as session:
            user = create_user(session, name, password, Role(role))
        response = client.post("/api/v1/auth/token", data={"username": name, "password": password})
        assert response.status_code == 200, response.text
        return Account(
            user.id, name, password, {"Authorization": f"Bearer {response.json()['access_token']}"}
        )

    return make


@pytest.fixture
def admin(make_user) -> Account:
    return make_user("admin")


def npz_bytes(length: int = 12, n_hands: int = 2, seed: int = 0, **extra: np.ndarray) -> bytes:
    rng = np.random.default_rng(seed)
    arrays = {
        "joint_pos": rng.uniform(-1, 1, (length, n_hands, 24)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (length, n_hands, 20)).astype(np.float32),
        "reward": rng.uniform(0, 1, length).astype(np.float32),
        "success": np.zeros(length, dtype=bool),
    }
    arrays.update(extra)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


@pytest.fixture
def upload(client, admin) -> Callable[..., int]:
    def do(
        task: str = "HandOver",
        length: int = 12,
        seed: int = 0,
        video: bytes | Literal["clip"] | None = "clip",
    ) -> int:
        """Upload a trajectory of ``length`` steps with ``video`` ("clip": a real clip of as many
        frames; None: no video); returns its id."""
        files = {"arrays": ("arrays.npz", npz_bytes(length, seed=seed), "application/octet-stream")}
        if video is not None:
            files["video"] = ("clip.mp4", mp4_clip(length) if video == "clip" else video, "video/mp4")
        response = client.post(
            "/api/v1/trajectories", headers=admin.headers, data={"task": task}, files=files
        )
        assert response.status_code == 201, response.text
        return response.json()["id"]

    return do


@pytest.fixture
def make_batch(client, admin, upload) -> Callable[..., tuple[int, list[tuple[int, int]]]]:
    """A batch of ``n_pairs`` pairs over fresh trajectories of one task: ``(batch_id, pairs)``."""

    def do(n_pairs: int = 3, labels_per_pair: int = 1, task: str = "HandOver", purpose: str = "train"):
        ids = [upload(task=task, seed=i) for i in range(n_pairs + 1)]
        pairs = [(ids[i], ids[i + 1]) for i in range(n_pairs)]
        body = {"purpose": purpose, "pairs": pairs, "labels_per_pair": labels_per_pair}
        response = client.post("/api/v1/batches", headers=admin.headers, json=body)
        assert response.status_code == 201, response.text
        return response.json()["id"], pairs

    return do


@dataclass
class LiveServer:
    """One API process that a test can stop, kill and start again on the same port and env."""

    url: str
    env: dict[str, str]
    process: services.Process | None = None
    port: int = 0

    def start(self, workers: int = 1) -> None:
        command = services.api_command(self.port, workers=workers, log_level="warning")
        self.process = services.spawn(command, env=self.env, cwd=ROOT)
        # Any answer below 500 means it serves; what /healthz reports is the tests' business.
        services.wait_healthy(self.url, 30, self.process, name="the live server", accept=lambda s: s < 500)

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)

    def stop(self) -> None:
        if self.process is not None:
            services.stop(self.process, grace=10)


def settings_variables(settings: Settings) -> dict[str, str]:
    """The ``DEXPREFS_*`` variables that point a process at ``settings``' database, broker,
    result backend, artifacts and secret: what a server or worker started by a test needs."""
    return {
        "DEXPREFS_DATABASE_URL": settings.database_url,
        "DEXPREFS_BROKER_URL": settings.broker_url,
        "DEXPREFS_RESULT_BACKEND": settings.result_backend,
        "DEXPREFS_ARTIFACTS_DIR": str(settings.artifacts_dir),
        "DEXPREFS_SECRET_KEY": settings.secret_key,
    }


@pytest.fixture
def settings_env(settings, monkeypatch) -> Iterator[None]:
    """The test's settings as ``DEXPREFS_*`` variables, for code that reads ``get_settings()``
    (the CLI, Celery tasks called directly); its cache is cleared before and after."""
    from server.config import get_settings

    for key, value in settings_variables(settings).items():
        monkeypatch.setenv(key, value)
    get_settings.cache_clear()
    yield
    get_settings.cache_clear()


@pytest.fixture
def live_server(settings) -> Iterator[LiveServer]:
    """A real uvicorn process on the test database (for concurrency, kill and browser tests)."""
    port = free_port()
    env = {
        **os.environ,
        **settings_variables(settings),
        "DEXPREFS_ENVIRONMENT": "test",
        "DEXPREFS_LEASE_SECONDS": str(settings.lease_seconds),
        "DEXPREFS_REPEAT_FRACTION": str(settings.repeat_fraction),
        "DEXPREFS_REPEAT_DELAY_SECONDS": str(settings.repeat_delay_seconds),
        "DEXPREFS_REQUIRE_FULL_VIEW": str(settings.require_full_view).lower(),
    }
    server = LiveServer(url=f"http://127.0.0.1:{port}", env=env, port=port)
    server.start()
    yield server
    server.stop()


CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
    "--autoplay-policy=no-user-gesture-required",
]


@pytest.fixture(scope="module")
def browser():
    """Debian's headless Chromium through Playwright (never a downloaded browser).

    Module scope: Playwright's sync API keeps an event loop running in this thread while it is
    open, which would break asyncio.run() in later tests.
    """
    if not Path(CHROMIUM).exists():
        pytest.fail("Debian chromium is missing: make test installs it (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield launched
        launched.close()
