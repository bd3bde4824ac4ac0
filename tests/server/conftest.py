"""Fixtures and marks that several files of the server tests share."""

from __future__ import annotations

import pytest

from server.artifacts import ArtifactStore
from tests.conftest import PG_URL
from tests.server.dashboard_rows import Built, build_evaluated_iteration

postgresql_only = pytest.mark.skipif(
    not PG_URL, reason="row-lock order: SQLite has one writer at a time and no row locks"
)


@pytest.fixture
def store(app) -> ArtifactStore:
    return app.state.store


@pytest.fixture
def built(db, store) -> Built:
    """The two iterations of ``build_evaluated_iteration``."""
    return build_evaluated_iteration(db, store)


@pytest.fixture
def sent(monkeypatch):
    """Celery messages the API sends after commit, by task name."""
    messages: list[tuple[str, tuple]] = []
    monkeypatch.setattr("server.jobs.send_now", lambda _settings, name, *args: messages.append((name, args)))
    return messages
