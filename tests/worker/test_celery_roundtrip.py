"""A real worker process takes a task sent by name from the API side, over the real broker."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from server.jobs import celery_client, queue_for
from server.migrate import head_revision
from tests.conftest import BROKER_URL, ROOT


@pytest.mark.slow
def test_worker_answers_a_task_sent_by_name(settings, tmp_path):
    if BROKER_URL.startswith("memory://"):
        broker = f"sqla+sqlite:///{tmp_path / 'broker.sqlite'}"  # the embedded default
    else:
        broker = BROKER_URL
    backend = f"db+sqlite:///{tmp_path / 'results.sqlite'}"
    env = os.environ | {
        "DEXPREFS_DATABASE_URL": settings.database_url,
        "DEXPREFS_BROKER_URL": broker,
        "DEXPREFS_RESULT_BACKEND": backend,
        "DEXPREFS_ARTIFACTS_DIR": str(settings.artifacts_dir),
        "DEXPREFS_SECRET_KEY": settings.secret_key,
    }
    command = [sys.executable, "-m", "celery", "-A", "worker.celery_app", "worker", "-Q", "sim,train", "-c", "1",
               "--pool", "solo", "--without-gossip", "--without-mingle", "--loglevel", "WARNING"]  # fmt: skip
    worker = subprocess.Popen(command, cwd=ROOT, env=env)
    try:
        client = celery_client(broker, backend)
        result = client.send_task("system.ping", queue=queue_for("system.ping"), routing_key="sim")
        answer = result.get(timeout=60)
        assert answer["schema"] == head_revision()
        assert answer["pid"] == worker.pid
    finally:
        worker.terminate()
        worker.wait(20)
