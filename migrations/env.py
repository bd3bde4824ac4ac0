"""Alembic environment: migrates the database named by the caller or by DEXPREFS_DATABASE_URL."""

from __future__ import annotations

from alembic import context

from server.config import get_settings
from server.db import models  # noqa: F401  (registers the tables on Base.metadata)
from server.db.base import Base
from server.db.session import create_db_engine

config = context.config
target_metadata = Base.metadata


def _url() -> str:
    return config.get_main_option("sqlalchemy.url") or get_settings().database_url


def run_migrations_offline() -> None:
    context.configure(url=_url(), target_metadata=target_metadata, literal_binds=True, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = create_db_engine(_url())
    with engine.connect() as connection:
        if connection.dialect.name == "sqlite":
            _run_without_foreign_keys(connection)
        else:
            _run(connection)
    engine.dispose()


def _run_without_foreign_keys(connection) -> None:  # type: ignore[no-untyped-def]
    # A batch migration rebuilds a SQLite table (copy, DROP, rename). With foreign keys on, the DROP
    # of a table that other rows reference fails, and deferring the keys does not help (the
    # dropped rows count as violations at commit). SQLite's own recipe for ALTER TABLE: keys off
    # for the rebuild, PRAGMA foreign_key_check before commit (a migration that rebuilds a
    # referenced table runs it). The pragma is a no-op inside a transaction, so it goes to the
    # driver's connection before the first one begins; the engine turns keys on for new ones.
    driver = connection.connection.driver_connection
    driver.execute("PRAGMA foreign_keys=OFF")
    try:
        _run(connection)
    finally:
        connection.rollback()  # what closing the connection does to a transaction left open
        driver.execute("PRAGMA foreign_keys=ON")


def _run(connection) -> None:  # type: ignore[no-untyped-def]
    # render_as_batch: SQLite cannot ALTER most constraints; batch mode rebuilds the table instead.
    context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
