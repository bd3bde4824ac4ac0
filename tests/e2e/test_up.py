"""`dexprefs up` (what `make run` starts) from an empty folder: migrate, admin, demo, API, worker."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from dexprefs import services
from server.jobs import celery_client
from server.migrate import head_revision

pytestmark = pytest.mark.slow


def test_up_serves_demo_videos_and_runs_a_worker(tmp_path: Path):
    port = services.free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("DEXPREFS_")}
    env |= {"DEXPREFS_DEMO_SEEDS_PER_TASK": "2", "DEXPREFS_DEMO_MAX_STEPS": "15"}
    command = [sys.executable, "-m", "dexprefs.cli", "up", "--port", str(port)]
    up = subprocess.Popen(command, cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True)
    base = f"http://127.0.0.1:{port}"
    try:
        try:
            services.wait_healthy(base, 240, up, name="dexprefs up")
        except services.ServiceError as exc:
            pytest.fail(f"{exc}\n{up.stderr.read() if up.poll() is not None else ''}")
        health = httpx.get(f"{base}/healthz").json()
        assert health["database"]["detail"].startswith("sqlite") and health["broker"]["detail"].startswith(
            "sqla+sqlite"
        )

        password = (tmp_path / "var" / "initial-admin-password").read_text().strip()
        token = httpx.post(
            f"{base}/api/v1/auth/token", data={"username": "admin", "password": password}
        ).json()
        headers = {"Authorization": f"Bearer {token['access_token']}"}
        pair = httpx.get(f"{base}/api/v1/pairs/next", headers=headers)
        assert pair.status_code == 200
        video = httpx.get(base + pair.json()["left"]["video_url"], headers={"Range": "bytes=0-11"})
        assert video.status_code == 206 and video.content[4:8] == b"ftyp"

        client = celery_client(
            f"sqla+sqlite:///{tmp_path / 'var' / 'broker.db'}",
            f"db+sqlite:///{tmp_path / 'var' / 'results.db'}",
        )
        answer = client.send_task("system.ping", queue="sim", routing_key="sim").get(timeout=90)
        assert answer["schema"] == head_revision()
        # The worker runs beat too: its tick is what moves an iteration on once labels are in.
        assert list((tmp_path / "var").glob("beat-schedule*")), "no beat schedule: the worker runs no beat"
    finally:
        up.send_signal(signal.SIGTERM)
        try:
            _, err = up.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            up.kill()
            _, err = up.communicate()
    assert f"http://127.0.0.1:{port}/" in err and password in err
    assert "Demo data:" in err
    assert up.returncode == 0, err[-2000:]
