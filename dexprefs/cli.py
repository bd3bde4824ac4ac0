"""The ``dexprefs`` command. Nothing imports this module; it ties server, worker and sim together."""

from __future__ import annotations

import os
import secrets
import signal
import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn, TransferSpeedColumn

from dexprefs import services
from dexprefs.evaluate_cli import evaluate
from dexprefs.iterations_cli import app as iteration_app
from dexprefs.report_cli import app as report_app
from dexprefs.teach_cli import teach
from dexprefs.train_cli import train

app = typer.Typer(
    help="DexPrefs: human preferences for human-like dexterous robot hands.", no_args_is_help=True
)
user_app = typer.Typer(help="Accounts.", no_args_is_help=True)
app.add_typer(user_app, name="user")
app.add_typer(iteration_app, name="iteration")
app.command("teach")(teach)
app.command("train")(train)
app.command("evaluate")(evaluate)
app.add_typer(report_app, name="report")
console = Console(stderr=True)


def fail(message: str, code: int = 1) -> typer.Exit:
    first_line = message.strip().splitlines()[0] if message.strip() else "failed"
    console.print(f"[red]error:[/red] {first_line}", highlight=False, soft_wrap=True)
    return typer.Exit(code)


def _settings():
    from pydantic import ValidationError

    from server.config import get_settings

    try:
        return get_settings()
    except ValidationError as exc:
        first = exc.errors()[0]
        raise fail(f"settings: {first.get('loc', ['?'])[0]}: {first['msg']}") from None


@app.command()
def migrate() -> None:
    """Bring the database to the newest schema (Alembic upgrade head)."""
    from server.migrate import upgrade

    settings = _settings()
    try:
        upgrade(settings.database_url)
    except Exception as exc:  # noqa: BLE001  (one readable line, not a traceback)
        raise fail(f"migration failed on {_redacted(settings.database_url)}: {_first_line(exc)}") from None
    console.print(f"database at {_redacted(settings.database_url)} is up to date")


@user_app.command("add")
def user_add(
    username: str,
    role: Annotated[str, typer.Option(help="labeler or admin")] = "labeler",
    password: Annotated[
        str | None, typer.Option(envvar="DEXPREFS_PASSWORD", help="read from DEXPREFS_PASSWORD or prompted")
    ] = None,
) -> None:
    """Create an account."""
    from pydantic import ValidationError

    from server.db.session import Database
    from server.schemas.users import UserCreate
    from server.services.errors import ServiceError
    from server.services.users import create_user

    if password is None:
        password = typer.prompt("password", hide_input=True, confirmation_prompt=True)
    try:
        body = UserCreate(username=username, password=password, role=role)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise fail(f"{first['loc'][0]}: {first['msg']}", 2) from None
    database = Database(_settings())
    try:
        with database.session() as session:
            user = create_user(session, body.username, body.password, body.role)
    except ServiceError as exc:
        raise fail(exc.message) from None
    finally:
        database.dispose()
    console.print(f"created {user.role.value} {user.username!r} (id {user.id})")


@app.command()
def serve(
    host: Annotated[str, typer.Option()] = "127.0.0.1",
    port: Annotated[int, typer.Option()] = 8000,
    workers: Annotated[int, typer.Option(help="uvicorn worker processes")] = 1,
) -> None:
    """Run the API and the labeling pages."""
    import uvicorn

    _settings()
    uvicorn.run(
        "server.app:create_app", factory=True, host=host, port=port, workers=workers, log_level="info"
    )


@app.command()
def worker(
    queues: Annotated[str, typer.Option(help="comma-separated: sim, train")] = "sim,train",
    concurrency: Annotated[int, typer.Option()] = 1,
) -> None:
    """Run a Celery worker on the given queues."""
    os.execvp(sys.executable, services.worker_command(queues, concurrency))


@app.command()
def up(
    host: Annotated[str, typer.Option()] = "127.0.0.1",
    port: Annotated[int, typer.Option()] = 8000,
    demo: Annotated[bool, typer.Option(help="create demo data on first start")] = True,
) -> None:
    """Migrate, then run the API and one worker on the embedded defaults until Ctrl-C."""
    settings = _settings()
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


@app.command()
def demo() -> None:
    """Create demo data: scripted hand motions on three tasks, rendered, in a train batch of pairs."""
    from dexprefs import demo as demo_module

    settings = _settings()
    migrate()
    try:
        batch_id = demo_module.run(settings, console)
    except Exception as exc:  # noqa: BLE001
        raise fail(f"demo failed: {_first_line(exc)}") from None
    console.print(f"demo batch {batch_id} is ready to label at /label")


@app.command()
def gold(
    from_batch: Annotated[int, typer.Option(help="take source trajectories from this batch's pairs")],
    pairs: Annotated[int, typer.Option(min=1, help="gold pairs to make")] = 5,
    jitter: Annotated[float, typer.Option(min=0.0, help="joint noise std (rad)")] = 0.08,
    labels_per_pair: Annotated[int | None, typer.Option(min=1)] = None,
) -> None:
    """Make a gold batch: trajectories against copies with joint jitter (the original is better)."""
    from rich.progress import MofNCompleteColumn

    from server.artifacts import ArtifactStore
    from server.db.models import Batch
    from server.db.session import Database
    from server.repositories import batches as batches_repo
    from worker.gold import make_gold_batch

    settings = _settings()
    database = Database(settings)
    try:
        with database.session() as session:
            if session.get(Batch, from_batch) is None:
                raise fail(f"batch {from_batch} not found")
            sources = batches_repo.trajectory_ids_by_first_pair(session, from_batch)[:pairs]
        columns = (TextColumn("gold pairs"), BarColumn(), MofNCompleteColumn())
        with Progress(*columns, console=console, transient=True) as progress:
            bar = progress.add_task("gold", total=len(sources))
            batch_id = make_gold_batch(
                database,
                ArtifactStore(settings.artifacts_dir),
                sources,
                labels_per_pair=labels_per_pair or settings.labels_per_pair,
                std_rad=jitter,
                progress=lambda done, total: progress.update(bar, completed=done),
            )
    except ValueError as exc:
        raise fail(str(exc)) from None
    finally:
        database.dispose()
    console.print(f"gold batch {batch_id}: {len(sources)} pairs")


@app.command()
def render(
    trajectory: Annotated[int | None, typer.Option(help="a stored trajectory id")] = None,
    npz: Annotated[
        Path | None, typer.Argument(help="or an .npz with qpos", exists=True, dir_okay=False)
    ] = None,
    task: Annotated[str | None, typer.Option(help="the task of the .npz (if it does not say)")] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="clip to write (for an .npz)")] = None,
) -> None:
    """Render a stored trajectory (into the artifact store and its row) or an .npz to a clip."""
    from rich.progress import MofNCompleteColumn, TimeElapsedColumn

    if (trajectory is None) == (npz is None):
        raise fail("give either --trajectory ID or an .npz file", 2)
    columns = (TextColumn("render"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as progress:
        bar = progress.add_task("render", total=None)

        def advance(done: int, total: int) -> None:
            progress.update(bar, completed=done, total=total)

        try:
            if trajectory is not None:
                from server.artifacts import ArtifactStore
                from server.db.session import Database
                from worker.rendering import render_stored_trajectory

                settings = _settings()
                database = Database(settings)
                try:
                    outcome = render_stored_trajectory(
                        database, ArtifactStore(settings.artifacts_dir), trajectory, progress=advance
                    )
                finally:
                    database.dispose()
                written = settings.artifacts_dir / outcome.video_path
                note = "" if outcome.rendered else " (already rendered)"
            else:
                from sim.video import render_npz

                info = render_npz(npz, out, task=task, progress=advance)
                written, note = Path(info.path), f" ({info.num_frames} frames, {info.pipeline_fps:.0f} fps)"
        except Exception as exc:  # noqa: BLE001
            raise fail(f"render failed: {_first_line(exc)}") from None
    console.print(f"wrote {written}{note}")


@app.command()
def export(
    out: Annotated[Path, typer.Option("--out", "-o", help="zip file to write")] = Path(
        "dexprefs-preferences.zip"
    ),
    batch: Annotated[int | None, typer.Option(help="only this batch")] = None,
) -> None:
    """Write the preference dataset (Parquet tables, npz arrays, dataset card) to a zip file."""
    from server.artifacts import ArtifactStore
    from server.db.models import Batch
    from server.db.session import Database
    from server.services.exports import stream_preferences

    settings = _settings()
    database = Database(settings)
    try:
        if batch is not None:
            with database.session() as session:
                if session.get(Batch, batch) is None:
                    raise fail(f"batch {batch} not found")
        tmp = out.with_name(out.name + ".part")
        written = 0
        columns = (TextColumn("export"), BarColumn(), DownloadColumn(), TransferSpeedColumn())
        with Progress(*columns, console=console, transient=True) as progress, open(tmp, "wb") as fh:
            task = progress.add_task("export", total=None)
            for chunk in stream_preferences(database.sessions, ArtifactStore(settings.artifacts_dir), batch):
                fh.write(chunk)
                written += len(chunk)
                progress.update(task, completed=written)
        tmp.replace(out)
    finally:
        database.dispose()
    console.print(f"wrote {out} ({written / 1e6:.1f} MB)")


@app.command()
def simulate(
    config: Annotated[
        Path, typer.Option("--config", help="simulation config, JSON or TOML (docs/teachers.md)")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="report folder")] = Path("simulation"),
    iterations: Annotated[int | None, typer.Option(min=1, help="overrides the config's iterations")] = None,
    server: Annotated[
        str | None, typer.Option(help="use this running server instead of starting one (needs --admin)")
    ] = None,
    admin: Annotated[str, typer.Option(help="with --server: the admin account")] = "admin",
    workers: Annotated[int, typer.Option(min=1, help="worker processes to start (embedded)")] = 1,
) -> None:
    """Run N iterations with synthetic teachers and evaluation after each; write a report folder.

    Without --server it migrates the configured database, starts the API and the workers on it,
    and makes its own admin and teacher accounts (passwords kept in simulate-accounts.json in the
    data directory).
    With --server the admin password comes from DEXPREFS_ADMIN_PASSWORD and the teachers'
    from DEXPREFS_TEACHER_PASSWORD.
    """
    from dexprefs.simulate import Api, Simulation, SimulationConfig, SimulationError
    from dexprefs.teachers import ApiError, SpecError, TeacherError, login, parse_teacher_specs

    try:
        sim_config = SimulationConfig.load(config)
        if iterations is not None:
            sim_config.iterations = iterations
        specs = parse_teacher_specs(sim_config.teachers)
    except (SimulationError, SpecError) as exc:
        raise fail(f"{config}: {exc}" if isinstance(exc, SpecError) else str(exc), code=2) from None
    if not specs:
        raise fail(f"{config}: 'teachers' is empty: the loop needs at least one teacher", code=2)
    out.mkdir(parents=True, exist_ok=True)

    def run(base_url: str, admin_name: str, admin_password: str, teacher_password: str) -> None:
        api = Api(base_url, login(base_url, admin_name, admin_password))
        try:
            Simulation(api, base_url, sim_config, specs, teacher_password, out, say=console.print).run()
        finally:
            api.close()

    try:
        if server is not None:
            admin_password = os.environ.get("DEXPREFS_ADMIN_PASSWORD")
            teacher_password = os.environ.get("DEXPREFS_TEACHER_PASSWORD")
            if not admin_password or not teacher_password:
                raise fail("--server needs DEXPREFS_ADMIN_PASSWORD and DEXPREFS_TEACHER_PASSWORD", code=2)
            run(server.rstrip("/"), admin, admin_password, teacher_password)
        else:
            settings = _settings()
            migrate()
            admin_name, admin_password, teacher_password = _simulation_accounts(settings)
            # SIGTERM unwinds like Ctrl-C, so the server and the workers started here stop too.
            signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
            logs = out / "logs"
            # Labels arrive through the API, which sends nothing per label: beat's poll is what
            # notices a full batch, so a short one keeps the loop from idling 30 s per iteration.
            poll = os.environ.get("DEXPREFS_ITERATION_POLL_SECONDS", "2")
            with services.launched(
                workers=workers,
                beat_schedule=logs / "beat-schedule",
                env={"DEXPREFS_ITERATION_POLL_SECONDS": poll},
                log_dir=logs,
            ) as launched:
                console.print(f"server at {launched.base_url}; logs in {logs}")
                run(launched.base_url, admin_name, admin_password, teacher_password)
    except (SimulationError, ApiError, TeacherError, services.ServiceError) as exc:
        raise fail(str(exc)) from None
    console.print(f"wrote {out / 'summary.md'}, {out / 'summary.json'} and the plots")


def _simulation_accounts(settings) -> tuple[str, str, str]:  # type: ignore[no-untyped-def]
    """An admin for the simulation and the teachers' password, kept in the data directory."""
    import json

    from server.db.models import Role
    from server.db.session import Database
    from server.repositories import users as users_repo
    from server.security import hash_password
    from server.services.users import create_user

    note = settings.data_dir / "simulate-accounts.json"
    accounts = json.loads(note.read_text()) if note.exists() else {}
    accounts.setdefault("admin_password", secrets.token_urlsafe(12))
    accounts.setdefault("teacher_password", secrets.token_urlsafe(12))
    database = Database(settings)
    try:
        with database.session() as session:
            user = users_repo.by_username(session, "simulate-admin")
            if user is None:
                create_user(session, "simulate-admin", accounts["admin_password"], Role.admin)
            elif not note.exists():
                user.password_hash = hash_password(accounts["admin_password"])
                session.commit()
    finally:
        database.dispose()
    note.parent.mkdir(parents=True, exist_ok=True)
    note.write_text(json.dumps(accounts))
    os.chmod(note, 0o600)
    return "simulate-admin", accounts["admin_password"], accounts["teacher_password"]


def _first_line(exc: BaseException) -> str:
    text = str(getattr(exc, "orig", None) or exc).strip()
    return text.splitlines()[0] if text else exc.__class__.__name__


def _redacted(url: str) -> str:
    from sqlalchemy.engine import make_url

    try:
        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001
        return "<unparseable url>"


if __name__ == "__main__":
    app()
