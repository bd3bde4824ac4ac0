"""``dexprefs.services``: the real API and a worker start, answer and are gone afterwards; a
process that dies at start is reported at once, with its log."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import psutil
import pytest

from dexprefs import services
from tests.conftest import ROOT, TEST_SECRET


def _environment(tmp_path: Path, admin_password: str | None = None) -> dict[str, str]:
    """Everything on files in ``tmp_path``: a migrated SQLite database (with an ``admin`` if
    ``admin_password`` is given) and a SQLite broker and result backend."""
    from server.config import Settings
    from server.db.models import Role
    from server.db.session import Database
    from server.migrate import upgrade
    from server.services.users import create_user

    database = f"sqlite:///{tmp_path / 'dexprefs.sqlite'}"
    upgrade(database)
    if admin_password is not None:
        db = Database(Settings(environment="test", database_url=database, secret_key=TEST_SECRET))
        try:
            with db.session() as session:
                create_user(session, "admin", admin_password, Role.admin)
        finally:
            db.dispose()
    return {
        "DEXPREFS_ENVIRONMENT": "test",
        "DEXPREFS_DATA_DIR": str(tmp_path / "data"),
        "DEXPREFS_DATABASE_URL": database,
        "DEXPREFS_BROKER_URL": f"sqla+sqlite:///{tmp_path / 'broker.sqlite'}",
        "DEXPREFS_RESULT_BACKEND": f"db+sqlite:///{tmp_path / 'results.sqlite'}",
        "DEXPREFS_ARTIFACTS_DIR": str(tmp_path / "artifacts"),
        "DEXPREFS_SECRET_KEY": TEST_SECRET,
    }


def _wait_for_line(log: Path, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        time.sleep(0.5)
    pytest.fail(f"{text!r} not in {log.name} after {timeout:g} s:\n{services.log_tail(log)}")


def _children() -> set[int]:
    """This process's child processes, zombies included (Celery renames its process title, so
    the parent link is what finds a worker)."""
    return {child.pid for child in psutil.Process().children(recursive=True)}


def _alive(pid: int) -> bool:
    """Running, not only a zombie: beat's process, orphaned when the worker exits, waits for
    PID 1 to reap it."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_launched_serves_the_api_and_a_worker_and_leaves_nothing_running(tmp_path):
    logs = tmp_path / "logs"
    env = _environment(tmp_path, admin_password="launched-admin-pw")
    before = _children()
    with services.launched(
        workers=1, beat_schedule=logs / "beat-schedule", env=env, log_dir=logs, cwd=ROOT, grace=20
    ) as running:
        health = httpx.get(running.base_url + "/healthz", timeout=10)
        assert health.status_code == 200, health.text
        # The variables reached the API: it knows the account made in this test's database.
        form = {"username": "admin", "password": "launched-admin-pw"}
        assert httpx.post(running.base_url + "/api/v1/auth/token", data=form, timeout=30).status_code == 200
        # The worker (with beat, as asked) connected to that broker and is waiting for tasks.
        _wait_for_line(logs / "worker-0.log", "ready.", 180)
        assert "beat: Starting" in (logs / "worker-0.log").read_text()
        assert "w0@" in (logs / "worker-0.log").read_text()
        assert all(process.poll() is None for process in running.processes)
        started = {process.pid for process in running.processes}
        assert started <= _children() - before
        family = _children() - before  # with the beat process the worker runs as its child
        base_url = running.base_url

    assert all(process.returncode is not None for process in running.processes)
    assert _children() == before  # stopped and reaped
    assert [pid for pid in family if _alive(pid)] == []  # no orphan left either
    with pytest.raises(httpx.ConnectError):
        httpx.get(base_url + "/healthz", timeout=5)


def test_stop_kills_a_process_that_ignores_sigterm_and_the_child_it_started(tmp_path):
    import sys

    # Like a worker inside a long task with its beat child: SIGTERM does not end it in time.
    script = (
        "import signal, subprocess, sys, time\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(300)'])\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(300)\n"
    )
    log = tmp_path / "stubborn.log"
    process = services.spawn([sys.executable, "-c", script], log=log)
    deadline = time.monotonic() + 30
    while not log.read_text().strip() and time.monotonic() < deadline:
        time.sleep(0.1)
    child = int(log.read_text().split()[0])
    assert _alive(child) and process.poll() is None
    started = time.monotonic()
    services.stop(process, grace=1.0)
    assert time.monotonic() - started < 10 and process.returncode == -9
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(child)  # its group went with it: no orphan


@pytest.mark.skipif(sys.platform != "linux", reason="the parent-death signal is Linux's prctl")
def test_a_spawned_process_ends_when_its_launcher_is_killed_with_sigkill(tmp_path):
    # Like a test's timeout killing `dexprefs simulate`: the launcher gets no chance to stop the
    # server and the worker it spawned, which lead process groups of their own.
    log = tmp_path / "launcher.log"
    launcher_script = (
        "import sys, time\n"
        "from dexprefs import services\n"
        "child = services.spawn([sys.executable, '-c', 'import time; time.sleep(300)'])\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(300)\n"
    )
    launcher = subprocess.Popen([sys.executable, "-c", launcher_script], cwd=ROOT, stdout=log.open("w"))
    deadline = time.monotonic() + 30
    while not log.read_text().strip() and time.monotonic() < deadline:
        time.sleep(0.1)
    child = int(log.read_text().split()[0])
    assert _alive(child) and os.getpgid(child) != os.getpgid(launcher.pid)
    launcher.kill()
    launcher.wait()
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(child)


def test_wait_healthy_fails_at_once_with_the_log_of_a_process_that_died(tmp_path):
    log = tmp_path / "api.log"
    port = services.free_port()
    command = services.api_command(port, app="server.no_such_module:create_app")
    process = services.spawn(command, log=log, cwd=ROOT)
    started = time.monotonic()
    with pytest.raises(services.ServiceError) as caught:
        services.wait_healthy(f"http://127.0.0.1:{port}", 300, process, log=log)
    # It returned because the process exited, long before the 300 s timeout.
    assert time.monotonic() - started < 60
    first, *rest = str(caught.value).splitlines()
    assert first == f"the API server exited with {process.returncode}; see {log}"
    assert process.returncode != 0
    assert any("server.no_such_module" in line for line in rest)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_launched_stops_the_workers_when_the_api_cannot_start(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        env = _environment(tmp_path)
        before = _children()
        with (
            pytest.raises(services.ServiceError, match="the API server exited with") as caught,
            services.launched(port=port, env=env, log_dir=tmp_path, cwd=ROOT),
        ):
            pytest.fail("launched yielded although the port was taken")
    assert "address already in use" in str(caught.value).lower()
    assert (tmp_path / "worker-0.log").exists()  # the worker was started ...
    assert _children() == before  # ... and is gone (stopped and reaped), like the API


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_gpu_worker_takes_the_gpu_queue_and_nothing_else(tmp_path):
    from celery.exceptions import TimeoutError as ResultTimeout

    from server.config import Settings
    from server.jobs import send_now

    env = _environment(tmp_path)
    settings = Settings(
        environment="test", database_url=env["DEXPREFS_DATABASE_URL"], broker_url=env["DEXPREFS_BROKER_URL"],
        result_backend=env["DEXPREFS_RESULT_BACKEND"], secret_key=TEST_SECRET,
    )  # fmt: skip
    with services.launched(workers=1, queues="gpu", env=env, log_dir=tmp_path / "logs", cwd=ROOT) as running:
        _wait_for_line(tmp_path / "logs" / "worker-0.log", "ready.", 180)
        on_gpu = send_now(settings, "system.ping", queue="gpu")
        on_sim = send_now(settings, "system.ping")  # the task name's queue, sim: no worker here takes it
        answer = on_gpu.get(timeout=120)
        assert answer["pid"] == running.workers[0].pid and answer["schema"]
        with pytest.raises(ResultTimeout):
            on_sim.get(timeout=5)
    with pytest.raises(ValueError, match="unknown queue 'gpus'"):
        send_now(settings, "system.ping", queue="gpus")


def test_the_worker_command_refuses_an_unknown_queue_in_one_line():
    from typer.testing import CliRunner

    from dexprefs.cli import app

    result = CliRunner().invoke(app, ["worker", "--queues", "sim,gpus"])
    assert result.exit_code == 1
    assert result.output.strip() == "error: --queues: unknown queue gpus; known: sim, train, gpu"
