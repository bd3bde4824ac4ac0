"""``dexprefs user``: accounts."""

from __future__ import annotations

from typing import Annotated

import typer

from dexprefs.cli_support import console, fail, load_settings

app = typer.Typer(help="Accounts.", no_args_is_help=True)


@app.command("add")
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
    database = Database(load_settings())
    try:
        with database.session() as session:
            user = create_user(session, body.username, body.password, body.role)
    except ServiceError as exc:
        raise fail(exc.message) from None
    finally:
        database.dispose()
    console.print(f"created {user.role.value} {user.username!r} (id {user.id})")
