"""What the ``dexprefs`` command modules share: the stderr console, the one-line error exit, the
settings read with a readable error."""

from __future__ import annotations

from typing import TYPE_CHECKING

import typer
from rich.console import Console

if TYPE_CHECKING:
    from server.config import Settings

console = Console(stderr=True)


def fail(message: str, code: int = 1) -> typer.Exit:
    """Prints the message's first line as an error; raise what it returns to exit with ``code``."""
    headline = message.strip().splitlines()[0] if message.strip() else "failed"
    console.print(f"[red]error:[/red] {headline}", highlight=False, soft_wrap=True)
    return typer.Exit(code)


def load_settings() -> Settings:
    """The settings (``DEXPREFS_*``); an invalid one exits 1 with its name and the reason."""
    from pydantic import ValidationError

    from server.config import get_settings

    try:
        return get_settings()
    except ValidationError as exc:
        first = exc.errors()[0]
        raise fail(f"settings: {first.get('loc', ['?'])[0]}: {first['msg']}") from None


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (of the database's own error for SQLAlchemy's)."""
    text = str(getattr(exc, "orig", None) or exc).strip()
    return text.splitlines()[0] if text else exc.__class__.__name__


def redacted(url: str) -> str:
    """A database URL with its password hidden."""
    from sqlalchemy.engine import make_url

    try:
        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001
        return "<unparseable url>"
