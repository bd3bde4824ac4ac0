"""``dexprefs teach``: run synthetic teachers (labeler accounts driven by a program) against a server."""

from __future__ import annotations

import threading
import time
from typing import Annotated

import typer
from rich.progress import Progress, TextColumn, TimeElapsedColumn

from dexprefs.cli_support import console, fail
from dexprefs.teachers.client import DEFAULT_SERVER, ApiError, TeacherClient, create_teacher_account, login
from dexprefs.teachers.runner import TeacherError, TeachStats, check_account_profile, run_teacher
from dexprefs.teachers.spec import SpecError, TeacherSpec, parse_teacher_specs

SPEC_HELP = "a teacher spec (repeatable), e.g. name=t1,criterion=jerk,noise=stochastic,beta=5"


def teach(
    teacher: Annotated[
        list[str], typer.Option("--teacher", "-t", help=SPEC_HELP, metavar="SPEC", show_default=False)
    ],
    server: Annotated[
        str, typer.Option(help="the DexPrefs server", envvar="DEXPREFS_SERVER")
    ] = DEFAULT_SERVER,
    admin: Annotated[str, typer.Option(help="admin account that creates missing teacher accounts")] = "admin",
    admin_password: Annotated[
        str | None,
        typer.Option(envvar="DEXPREFS_ADMIN_PASSWORD", help="read from DEXPREFS_ADMIN_PASSWORD or prompted"),
    ] = None,
    teacher_password: Annotated[
        str | None,
        typer.Option(
            envvar="DEXPREFS_TEACHER_PASSWORD",
            help="password of the teacher accounts (set on creation, used to log in); "
            "read from DEXPREFS_TEACHER_PASSWORD or prompted",
        ),
    ] = None,
    max_labels: Annotated[
        int | None, typer.Option(min=1, help="stop each teacher after this many labels")
    ] = None,
    until_empty: Annotated[
        bool, typer.Option("--until-empty/--wait", help="stop when nothing is left, or wait for new pairs")
    ] = True,
    poll_seconds: Annotated[float, typer.Option(min=0.1, help="with --wait: seconds between polls")] = 2.0,
) -> None:
    """Label pairs with synthetic teachers through the HTTP API, one thread per teacher.

    SPEC is comma-separated key=value. name: the account's username (required). criterion: jerk
    (default), joint_limit_margin, finger_spread, action_magnitude, or module:function. noise:
    oracle (default), stochastic (beta=1), mistake (eps=0.1), equal (threshold=0.1), myopic
    (gamma=0.9), skip (needs skip_threshold); join several with '+'; they only fill in defaults.

    Parameters: beta (number; inf or none = oracle), eps, threshold (not_sure when the two scores
    are less than threshold x their mean magnitude apart; threshold_scale=absolute makes it a
    gap in criterion units), gamma, skip_threshold (criterion units), seed (integer).

    Example: -t name=t1,criterion=jerk,noise=stochastic,beta=5,threshold=0.1,seed=0

    Missing accounts are created as labelers by the admin (their parameters in the profile);
    existing ones are reused when their stored parameters match the spec. Ctrl-C stops. See
    docs/teachers.md.
    """
    try:
        specs = parse_teacher_specs(teacher)
    except SpecError as exc:
        raise fail(str(exc), 2) from None
    if teacher_password is None:
        teacher_password = typer.prompt("teacher accounts' password", hide_input=True)
    if len(teacher_password) < 8:
        raise fail("the teacher password needs at least 8 characters", 2)

    _ensure_accounts(server, specs, teacher_password, admin, admin_password)

    stop = threading.Event()
    stats = {s.name: TeachStats(s.name, s.teacher) for s in specs}
    failures: dict[str, str] = {}

    def work(spec: TeacherSpec) -> None:
        try:
            run_teacher(
                server, spec.name, teacher_password, spec.teacher, stop=stop, max_labels=max_labels,
                until_empty=until_empty, poll_seconds=poll_seconds, stats=stats[spec.name],
            )  # fmt: skip
        except TeacherError as exc:
            failures[spec.name] = str(exc)
        except Exception as exc:  # noqa: BLE001  (reported in the summary, not a thread traceback)
            failures[spec.name] = f"{exc.__class__.__name__}: {exc}"

    threads = [threading.Thread(target=work, args=(s,), name=f"teacher-{s.name}", daemon=True) for s in specs]
    columns = (TextColumn("{task.description:<16}"), TextColumn("{task.fields[counts]}"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        rows = {s.name: progress.add_task(s.name, total=None, counts="starting") for s in specs}
        for thread in threads:
            thread.start()
        try:
            while any(thread.is_alive() for thread in threads):
                for name, row in rows.items():
                    progress.update(row, counts=_counts(stats[name]))
                time.sleep(0.2)
        except KeyboardInterrupt:
            stop.set()
            console.print("stopping after the current pairs ...")
        for thread in threads:
            thread.join()
        for name, row in rows.items():
            progress.update(row, counts=_counts(stats[name]))

    _summary(specs, stats, failures)
    broken = [name for name in stats if name in failures or stats[name].stopped == "errors"]
    if broken:
        first = broken[0]
        raise fail(f"{first}: {failures.get(first) or stats[first].last_error}")


def _counts(s: TeachStats) -> str:
    text = (
        f"{s.posted} labels (L {s.labels['left']} R {s.labels['right']} ? {s.labels['not_sure']}) "
        f"skip {s.skipped} 409 {s.conflicts}"
    )
    if s.errors:
        text += f" err {s.errors}"
    return text + (f" {s.stopped}" if s.stopped else "")


def _summary(specs: list[TeacherSpec], stats: dict[str, TeachStats], failures: dict[str, str]) -> None:
    """One line per teacher on stdout."""
    for spec in specs:
        s = stats[spec.name]
        ended = f"failed: {failures[spec.name]}" if spec.name in failures else s.stopped
        typer.echo(
            f"{spec.name} ({spec.teacher.criterion}, {'+'.join(spec.teacher.noise_models)}): "
            f"{s.posted} labels (left {s.labels['left']}, right {s.labels['right']}, "
            f"not_sure {s.labels['not_sure']}), {s.skipped} skipped, {s.conflicts} refused (409), "
            f"{s.errors} errors, {s.elapsed_s:.1f} s; ended: {ended}"
        )


def _ensure_accounts(
    server: str, specs: list[TeacherSpec], password: str, admin: str, admin_password: str | None
) -> None:
    """Log each teacher in; create the missing ones (asking for the admin password only then)."""
    admin_token: str | None = None
    for spec in specs:
        try:
            with TeacherClient(server) as client:
                try:
                    client.login(spec.name, password)
                except ApiError as exc:
                    if exc.status != 401:
                        raise
                else:
                    check_account_profile(client, spec.name, spec.teacher)
                    console.print(f"reusing teacher account {spec.name!r}")
                    continue
            if admin_token is None:
                if admin_password is None:
                    admin_password = typer.prompt(f"password of admin {admin!r}", hide_input=True)
                admin_token = login(server, admin, admin_password)
            if not create_teacher_account(server, admin_token, spec.name, password, spec.teacher):
                raise fail(
                    f"account {spec.name!r} exists but the teacher password does not log in "
                    "(another password, or the account is inactive)"
                )
            console.print(f"created teacher account {spec.name!r} ({'+'.join(spec.teacher.noise_models)})")
        except ApiError as exc:
            if exc.status == 0:
                raise fail(f"cannot reach {server}: {exc.message}") from None
            raise fail(str(exc)) from None
        except TeacherError as exc:
            raise fail(str(exc)) from None
