"""Starting and stopping DexPrefs' own processes: the API server (uvicorn) and Celery workers.

``dexprefs up``, ``dexprefs simulate``, the tests and the benchmarks all start them through this
module. It imports only the standard library and httpx, so the CLI pays nothing for it, and the
processes it starts import the server and the worker themselves.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

API_APP = "server.app:create_app"
WORKER_APP = "worker.celery_app"

Process = subprocess.Popen[bytes]


class ServiceError(RuntimeError):
    """A process did not start serving. The first line of the message says what happened; the
    lines after it, when there is a log, are that log's last lines."""


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that nothing listens on at this moment (the OS picks it)."""
    with socket.socket() as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def api_command(
    port: int,
    host: str = "127.0.0.1",
    *,
    app: str = API_APP,
    factory: bool = True,
    workers: int | None = None,
    log_level: str | None = None,
    extra: Sequence[str] = (),
) -> list[str]:
    """The uvicorn command line serving ``app`` (by default the DexPrefs API factory).

    ``workers`` or ``log_level`` None leaves uvicorn's default (``WEB_CONCURRENCY`` or one
    process; ``info``)."""
    command = [sys.executable, "-m", "uvicorn", app, *(["--factory"] if factory else [])]
    command += ["--host", host, "--port", str(port)]
    if workers is not None:
        command += ["--workers", str(workers)]
    if log_level is not None:
        command += ["--log-level", log_level]
    return [*command, *extra]


def worker_command(
    queues: str = "sim,train",
    concurrency: int = 1,
    *,
    pool: str | None = None,
    name: str | None = None,
    beat_schedule: Path | None = None,
    loglevel: str = "INFO",
) -> list[str]:
    """The Celery worker command line on ``queues`` (comma-separated).

    ``pool`` None keeps Celery's default (prefork); ``name`` is the node name (``-n``, e.g.
    ``w0@%h``), needed when several workers share a host; ``beat_schedule`` makes this worker
    run beat too (``-B``) with that schedule file."""
    command = [sys.executable, "-m", "celery", "-A", WORKER_APP, "worker", "-Q", queues]
    command += ["-c", str(concurrency), *(["--pool", pool] if pool else [])]
    command += ["--without-gossip", "--without-mingle", "--loglevel", loglevel]
    if name is not None:
        command += ["-n", name]
    if beat_schedule is not None:
        command += ["-B", "-s", str(beat_schedule)]
    return command


def beat_command(schedule: Path, loglevel: str = "INFO") -> list[str]:
    """Celery beat on its own (the periodic ``iteration.tick``), with ``schedule`` as its file."""
    return [
        sys.executable,
        "-m",
        "celery",
        "-A",
        WORKER_APP,
        "beat",
        "-s",
        str(schedule),
        "--loglevel",
        loglevel,
    ]


def spawn(
    command: Sequence[str],
    *,
    env: Mapping[str, str] | None = None,
    log: Path | None = None,
    cwd: Path | None = None,
) -> Process:
    """Start ``command`` as the leader of a new process group (so that :func:`stop` also reaches
    what it starts, such as a worker's beat); with ``log``, its stdout and stderr are appended to
    that file (made with its folder if missing), otherwise they are this process's own.

    On Linux the child gets SIGTERM when the process that started it dies, however it dies: a
    launcher killed with SIGKILL (a test's timeout, an OOM kill) leaves no server or worker
    behind, since its own group is not theirs."""
    preexec = _terminate_with_parent if sys.platform == "linux" else None
    if log is None:
        return subprocess.Popen(list(command), env=env, cwd=cwd, start_new_session=True, preexec_fn=preexec)
    log.parent.mkdir(parents=True, exist_ok=True)
    # The child holds its own copy of the descriptor, so this one can close at once.
    with open(log, "ab") as out:
        return subprocess.Popen(
            list(command), env=env, cwd=cwd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
            preexec_fn=preexec,
        )  # fmt: skip


def _terminate_with_parent() -> None:
    """In the forked child, before exec: ask Linux for SIGTERM when the parent dies
    (``prctl(PR_SET_PDEATHSIG, SIGTERM)``)."""
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)


def stop(*processes: subprocess.Popen[Any], grace: float = 30.0) -> None:
    """SIGTERM to every process still running, then SIGKILL to those that have not exited
    ``grace`` seconds later; then SIGKILL to whatever is left in each one's process group (a
    worker killed during a long task leaves its beat child behind, which would go on sending
    ticks). Returns once all of them have exited."""
    for process in processes:
        if process.poll() is None:
            process.terminate()
    deadline = time.monotonic() + grace
    for process in processes:
        try:
            process.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            # A graceful stop can wait on open keep-alive connections or a running task.
            process.kill()
            process.wait()
        _kill_group(process.pid)


def _kill_group(leader: int) -> None:
    """SIGKILL every process left in the group that ``leader`` (started by :func:`spawn`) led."""
    with contextlib.suppress(ProcessLookupError, PermissionError):  # an empty group: all exited
        os.killpg(leader, signal.SIGKILL)


def answered_200(status: int) -> bool:
    return status == 200


def log_tail(log: Path, lines: int = 30, chars: int = 4000) -> str:
    """The last ``lines`` lines of ``log`` (at most ``chars`` characters); empty if unreadable."""
    try:
        text = log.read_bytes()[-chars:].decode(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.splitlines()[-lines:])


def wait_healthy(
    base_url: str,
    timeout: float,
    process: subprocess.Popen[Any] | None = None,
    *,
    log: Path | None = None,
    name: str = "the API server",
    accept: Callable[[int], bool] = answered_200,
) -> None:
    """Poll ``{base_url}/healthz`` until its status passes ``accept`` (by default: 200).

    Raises ServiceError at once if ``process`` exits first, and after ``timeout`` seconds
    otherwise; either message names ``log`` and ends with its last lines."""
    see = f"; see {log}" if log is not None else ""
    deadline = time.monotonic() + timeout
    while True:
        if process is not None and process.poll() is not None:
            raise ServiceError(f"{name} exited with {process.returncode}{see}" + _tail_lines(log))
        try:
            if accept(httpx.get(base_url + "/healthz", timeout=2).status_code):
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise ServiceError(f"{name} did not answer /healthz in {timeout:g} s{see}" + _tail_lines(log))
        time.sleep(0.25)


def _tail_lines(log: Path | None) -> str:
    tail = log_tail(log) if log is not None else ""
    return f"\n--- last lines of {log.name}\n{tail}" if log is not None and tail else ""


@dataclass(frozen=True)
class Launched:
    """What ``launched`` started: the API's URL and process, and the worker processes."""

    base_url: str
    api: Process
    workers: tuple[Process, ...]

    @property
    def processes(self) -> tuple[Process, ...]:
        return (self.api, *self.workers)


@contextmanager
def launched(
    *,
    port: int | None = None,
    host: str = "127.0.0.1",
    workers: int = 1,
    beat_schedule: Path | None = None,
    env: Mapping[str, str] | None = None,
    log_dir: Path | None = None,
    cwd: Path | None = None,
    api_log_level: str | None = "warning",
    queues: str = "sim,train",
    pool: str | None = "solo",
    worker_name: str | None = "w{i}@%h",
    health_timeout: float = 120.0,
    accept: Callable[[int], bool] = answered_200,
    grace: float = 30.0,
) -> Iterator[Launched]:
    """The API on ``host:port`` (a free port if None) and ``workers`` Celery workers on
    ``queues``, each with concurrency 1; yields once ``/healthz`` passes ``accept``.

    - ``beat_schedule``: the first worker runs beat too, with this schedule file;
    - ``env``: variables set over this process's environment for all of them;
    - ``log_dir``: each one's output goes to ``api.log`` / ``worker-<i>.log`` there (appended),
      otherwise to this process's stdout and stderr;
    - ``worker_name``: the node name, ``{i}`` replaced by the worker's index; None: Celery's.

    On leaving, however that happens, every process gets SIGTERM and, ``grace`` seconds later,
    SIGKILL if still running; raises ServiceError if the API exits or stays silent at start."""
    port = free_port(host) if port is None else port
    environment = os.environ | dict(env) if env is not None else None
    api_log = log_dir / "api.log" if log_dir is not None else None
    processes: list[Process] = []
    try:
        api = spawn(api_command(port, host, log_level=api_log_level), env=environment, log=api_log, cwd=cwd)
        processes.append(api)
        for i in range(workers):
            command = worker_command(
                queues,
                pool=pool,
                name=worker_name.format(i=i) if worker_name is not None else None,
                beat_schedule=beat_schedule if i == 0 else None,
            )
            log = log_dir / f"worker-{i}.log" if log_dir is not None else None
            processes.append(spawn(command, env=environment, log=log, cwd=cwd))
        base_url = f"http://{_reachable(host)}:{port}"
        wait_healthy(base_url, health_timeout, api, log=api_log, accept=accept)
        yield Launched(base_url, api, tuple(processes[1:]))
    finally:
        stop(*processes, grace=grace)


def _reachable(host: str) -> str:
    """Where this machine reaches a server bound to ``host``: loopback for the wildcards."""
    if host in ("", "0.0.0.0"):
        return "127.0.0.1"
    if host == "::":
        return "[::1]"
    return f"[{host}]" if ":" in host else host
