"""``dexprefs iteration ...``: start an iteration from a config file and watch its phases."""

from __future__ import annotations

import json
import time
import tomllib
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

from dexprefs.cli_support import console, fail

app = typer.Typer(
    help="Iterations of the loop: train, collect, render, label, train the RM.", no_args_is_help=True
)


def _load(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise fail(f"cannot read {path}: {exc.strerror}") from None
    try:
        return tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise fail(f"{path} is not valid {'TOML' if path.suffix == '.toml' else 'JSON'}: {exc}") from None


def _database():
    from server.config import get_settings
    from server.db.session import Database

    settings = get_settings()
    return settings, Database(settings)


@app.command()
def start(config: Annotated[Path, typer.Option("--config", help="iteration config, JSON or TOML")]) -> None:
    """Start an iteration (the body of POST /api/v1/iterations); prints its id."""
    from pydantic import ValidationError

    from server.schemas.iterations import IterationCreate
    from server.services.errors import ServiceError
    from server.services.iterations import create_iteration

    try:
        body = IterationCreate.model_validate(_load(config))
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'config'}: {e['msg']}" for e in exc.errors())
        raise fail(f"{config}: {problems}") from None
    settings, database = _database()
    try:
        with database.session() as session:
            iteration = create_iteration(session, settings, body)
    except ServiceError as exc:
        raise fail(exc.message) from None
    finally:
        database.dispose()
    typer.echo(iteration.id)


def _read(iteration_id: int):
    from server.services.errors import NotFound
    from server.services.iterations import detail

    _settings, database = _database()
    try:
        with database.session() as session:
            return detail(session, iteration_id)
    except NotFound as exc:
        raise fail(exc.message) from None
    finally:
        database.dispose()


@app.command()
def status(
    iteration_id: int,
    watch: Annotated[bool, typer.Option(help="refresh until the iteration finishes")] = False,
    interval: Annotated[float, typer.Option(min=0.2, help="seconds between refreshes")] = 2.0,
) -> None:
    """Phase and per-phase progress bars of an iteration; failed jobs with their reasons."""
    from server.db.models import IterationStatus

    finished = (IterationStatus.done, IterationStatus.failed, IterationStatus.cancelled)
    shown = _read(iteration_id)
    columns = (
        TextColumn("{task.description:<18}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[state]}"),
    )
    with Progress(*columns, console=console, transient=False) as bars:
        rows = {
            p.phase: bars.add_task(p.phase, total=max(p.total, 1), completed=p.current, state=p.state)
            for p in shown.progress
        }
        while watch and shown.status not in finished:
            time.sleep(interval)
            shown = _read(iteration_id)
            for p in shown.progress:
                bars.update(rows[p.phase], total=max(p.total, 1), completed=p.current, state=p.state)
    console.print(f"iteration {shown.id} (index {shown.index}): {shown.status}, phase {shown.phase}")
    for job in shown.jobs:
        if job.error:
            console.print(
                f"  job {job.id} {job.kind} {job.target_id}: {job.status}: {job.error.splitlines()[0]}"
            )
    if shown.error:
        raise fail(shown.error)


@app.command()
def cancel(iteration_id: int) -> None:
    """Cancel an iteration; its queued and running jobs are marked cancelled."""
    from server.services.errors import ServiceError
    from server.services.iterations import cancel as cancel_iteration

    _settings, database = _database()
    try:
        with database.session() as session:
            cancel_iteration(session, iteration_id)
    except ServiceError as exc:
        raise fail(exc.message) from None
    finally:
        database.dispose()
    console.print(f"iteration {iteration_id} cancelled")
