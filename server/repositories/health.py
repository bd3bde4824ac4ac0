"""SQL of the health check (``GET /healthz``): whether the database answers, and its schema revision.

It runs on a plain connection, not a session: the check opens its own connection from the engine
so that a broken pool or database shows as a failure of this call alone.
"""

from __future__ import annotations

from sqlalchemy import Connection, inspect, text


def schema_revision(connection: Connection) -> str | None:
    """The Alembic revision the database's schema is at (None without a row), after a ``SELECT 1``
    that shows the database answers; raises whatever the driver raises when it does not."""
    connection.execute(text("SELECT 1"))
    return connection.execute(text("SELECT version_num FROM alembic_version")).scalar()


def has_schema_table(connection: Connection) -> bool:
    """Whether the database has Alembic's ``alembic_version`` table, i.e. was ever migrated."""
    return inspect(connection).has_table("alembic_version")
