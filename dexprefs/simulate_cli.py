"""``dexprefs simulate``: iterations of the loop labelled by synthetic teachers, with a report folder."""

from __future__ import annotations

import os
import secrets
import signal
import sys
from pathlib import Path
from typing import Annotated

import typer

from dexprefs import services
from dexprefs.cli_support import console, fail, load_settings
from dexprefs.services_cli import migrate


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
            if sim_config.pretrained:
                raise fail(
                    f"{config}: 'pretrained' is copied into the embedded server's artifact store; with "
                    "--server copy the checkpoint into that server's store and name it in "
                    "iteration.originals_from",
                    code=2,
                )
            admin_password = os.environ.get("DEXPREFS_ADMIN_PASSWORD")
            teacher_password = os.environ.get("DEXPREFS_TEACHER_PASSWORD")
            if not admin_password or not teacher_password:
                raise fail("--server needs DEXPREFS_ADMIN_PASSWORD and DEXPREFS_TEACHER_PASSWORD", code=2)
            run(server.rstrip("/"), admin, admin_password, teacher_password)
        else:
            settings = load_settings()
            if sim_config.pretrained:
                sim_config.iteration["originals_from"] = _store_pretrained(sim_config.pretrained, settings)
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


def _store_pretrained(folders: dict[str, Path], settings) -> dict[str, str]:  # type: ignore[no-untyped-def]
    """Copy each task's checkpoint folder into the artifact store (once: the copy is named by a hash
    of its weights, so a resumed run finds it) and return ``originals_from``."""
    import hashlib
    import shutil

    from server.artifacts import ArtifactStore

    store = ArtifactStore(settings.artifacts_dir)
    names: dict[str, str] = {}
    for task, folder in folders.items():
        digest = hashlib.sha256((folder / "model.safetensors").read_bytes()).hexdigest()[:12]
        relative = f"pretrained/{task}-{digest}"
        if not store.path(relative).is_dir():
            staging = store.path(f"pretrained/.{task}-{digest}-{os.getpid()}")
            shutil.copytree(folder, staging)
            staging.rename(store.path(relative))
        names[task] = relative
    return names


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
