"""Small tasks that tell whether a worker is alive and sees the same database and artifacts."""

from __future__ import annotations

import os
import socket

from server.config import get_settings
from server.repositories.health import schema_revision
from worker.celery_app import app
from worker.jobs import worker_database


@app.task(name="system.ping")
def ping() -> dict[str, object]:
    settings = get_settings()
    database = worker_database(settings)
    try:
        with database.engine.connect() as connection:
            revision = schema_revision(connection)
    finally:
        database.dispose()
    return {"host": socket.gethostname(), "pid": os.getpid(), "schema": revision}
