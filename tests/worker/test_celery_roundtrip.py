"""A real worker process takes a task sent by name from the API side, over the real broker."""

from __future__ import annotations

import os

import pytest

from dexprefs import services
from server.jobs import celery_client, queue_for
from server.migrate import head_revision
from tests.conftest import BROKER_URL, ROOT, settings_variables


@pytest.mark.slow
def test_worker_answers_a_task_sent_by_name(settings, tmp_path):
    if BROKER_URL.startswith("memory://"):
        broker = f"sqla+sqlite:///{tmp_path / 'broker.sqlite'}"  # the embedded default
    else:
        broker = BROKER_URL
    backend = f"db+sqlite:///{tmp_path / 'results.sqlite'}"
    live = settings.model_copy(update={"broker_url": broker, "result_backend": backend})
    env = os.environ | settings_variables(live)
    worker = services.spawn(services.worker_command(pool="solo", loglevel="WARNING"), env=env, cwd=ROOT)
    try:
        client = celery_client(broker, backend)
        result = client.send_task("system.ping", queue=queue_for("system.ping"), routing_key="sim")
        answer = result.get(timeout=60)
        assert answer["schema"] == head_revision()
        assert answer["pid"] == worker.pid
    finally:
        services.stop(worker, grace=20)
