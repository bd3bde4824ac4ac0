"""``dexprefs migrate``, ``serve``, ``worker`` and ``up``: the database schema and the processes
that serve the API and run the jobs."""

from __future__ import annotations

import os
import secrets
import signal
import sys
import time
from typing import Annotated

import typer

from dexprefs import services
from dexprefs.cli_support import console, fail, first_line, load_settings, redacted


def migrate() -> None:
    """Bring the database to the newest schema (Alembic upgrade head)."""
    from server.migrate import upgrade

    settings = load_settings()
    try:
        upgrade(settings.database_url)
    except Exception as exc:  # noqa: BLE001  (one readable line, not a traceback)
        raise fail(f"migration failed on {redacted(settings.database_url)}: {first_line(exc)}") from None
    console.print(f"database at {redacted(settings.database_url)} is up to date")


def serve(
    host: Annotated[str, typer.Option()] = "127.0.0.1",
    port: Annotated[int, typer.Option()] = 8000,
    workers: Annotated[int, typer.Option(help="uvicorn worker processes")] = 1,
) -> None:
    """Run the API and the labeling pages."""
    import uvicorn

    load_settings()
    uvicorn.run(
        "server.app:create_app", factory=True, host=host, port=port, workers=workers, log_level="info"
    )


def worker(
    queues: Annotated[
        str, typer.Option(help="comma-separated: sim, train, gpu (training jobs whose config asks for cuda)")
    ] = "sim,train",
    concurrency: Annotated[int, typer.Option()] = 1,
) -> None:
    """Run a Celery worker on the given queues. A GPU machine's worker takes ``gpu`` (and may take
    ``train``); the PPO and RM jobs of an iteration whose ``ppo``/``finetune_ppo``/``rm`` config
    says ``"device": "cuda"`` go to ``gpu``."""
    from server.jobs import QUEUES

    names = [name.strip() for name in queues.split(",") if name.strip()]
    unknown = [name for name in names if name not in QUEUES]
    if not names:
        raise fail(f"--queues: name at least one of {', '.join(QUEUES)}")
    if unknown:
        raise fail(f"--queues: unknown queue {', '.join(unknown)}; known: {', '.join(QUEUES)}")
    os.execvp(sys.executable, services.worker_command(",".join(names), concurrency))


def up(
    host: Annotated[str, typer.Option()] = "127.0.0.1",
    port: Annotated[int, typer.Option()] = 8000,
    demo: Annotated[bool, typer.Option(help="create demo data on first start")] = True,
) -> None:
    """Migrate, then run the API and one worker on the embedded defaults until Ctrl-C."""
    settings = load_settings()
    migrate()
    password_note = _ensure_admin(settings)
    if demo:
        _run_demo_once(settings)

    # SIGTERM unwinds like Ctrl-C: the API and the worker stop, and `up` exits 0. A second one
    # is ignored so that it cannot cut the teardown short and leave a child behind.
    def interrupt(*_args: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    launched: services.Launched | None = None
    try:
        with services.launched(
            port=port,
            host=host,
            api_log_level=None,
            pool=None,
            worker_name=None,
            # Labels arrive through the API, which sends nothing per label: beat's periodic tick is
            # what moves an iteration on once its batch is labelled.
            beat_schedule=settings.data_dir / "beat-schedule",
            grace=15,
            accept=lambda _status: True,  # serving is enough: a broker that is down shows on /healthz
        ) as launched:
            console.print(f"\n[bold]DexPrefs is running at http://{host}:{port}/[/bold]  (API docs: /docs)")
            console.print(password_note)
            console.print("Ctrl-C stops the API and the worker.\n")
            while all(child.poll() is None for child in launched.processes):
                time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    except services.ServiceError as exc:
        raise fail(str(exc)) from None
    codes = [child.returncode for child in launched.processes] if launched is not None else []
    if any(code not in (0, -signal.SIGTERM, None) for code in codes):
        raise fail(f"a process exited with {codes}")


def _ensure_admin(settings) -> str:  # type: ignore[no-untyped-def]
    """On first start, an ``admin`` account with a random password kept in the data directory
    (``DEXPREFS_DATA_DIR``, ``var/`` by default)."""
    from server.db.models import Role
    from server.db.session import Database
    from server.repositories import users as users_repo
    from server.services.users import create_user

    note_file = settings.data_dir / "initial-admin-password"
    database = Database(settings)
    try:
        with database.session() as session:
            if users_repo.count(session) == 0:
                password = secrets.token_urlsafe(12)
                create_user(session, "admin", password, Role.admin)
                note_file.parent.mkdir(parents=True, exist_ok=True)
                note_file.write_text(password + "\n")
                os.chmod(note_file, 0o600)
    finally:
        database.dispose()
    if note_file.exists():
        return (
            f"Log in as [bold]admin[/bold] with password [bold]{note_file.read_text().strip()}[/bold] "
            f"(kept in {note_file}); add labelers with `dexprefs user add NAME`."
        )
    return "Log in with an account made by `dexprefs user add NAME --role admin`."


def _run_demo_once(settings) -> None:  # type: ignore[no-untyped-def]
    marker = settings.data_dir / "demo-done"
    if marker.exists():
        return
    from dexprefs import demo as demo_module

    demo_module.run(settings, console)
    marker.write_text(time.strftime("%Y-%m-%dT%H:%M:%S") + "\n")
