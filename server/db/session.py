"""Engine and sessions for SQLite (embedded default) and PostgreSQL (production)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import Connection, make_url
from sqlalchemy.orm import Session, SessionTransaction, sessionmaker

from server.config import Settings

WRITE_OPTION = "dexprefs_write"


def create_db_engine(
    url: str,
    *,
    sqlite_synchronous: str = "NORMAL",
    pool_size: int = 20,
    pool_timeout: float = 30.0,
    immediate_transactions: bool = False,
) -> Engine:
    """``immediate_transactions`` (SQLite only): every transaction begins as a writer (see
    :class:`Database`)."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(
            url, pool_size=pool_size, max_overflow=pool_size, pool_timeout=pool_timeout, pool_pre_ping=True
        )

    if parsed.database and parsed.database != ":memory:":
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
    # One connection per request thread (anyio's pool has 40): SQLite connections are cheap, and a
    # request waiting on the write lock must not also wait for a pooled connection.
    engine = create_engine(
        url,
        connect_args={"timeout": 30, "check_same_thread": False},
        pool_size=pool_size * 2,
        max_overflow=pool_size,
        pool_timeout=pool_timeout,
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Take transaction control from the sqlite3 module so that BEGIN is ours (see _on_begin).
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA synchronous={sqlite_synchronous}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=30000")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        # A deferred transaction that reads and then writes cannot wait for a concurrent writer in
        # WAL mode (SQLITE_BUSY_SNAPSHOT fails at once); BEGIN IMMEDIATE takes the write lock up
        # front and waits on busy_timeout instead.
        immediate = immediate_transactions or conn.get_execution_options().get(WRITE_OPTION, False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=False)


_WRITE_LOCKS: dict[str, threading.Lock] = {}
_WRITE_LOCKS_GUARD = threading.Lock()
_HELD_LOCK = "dexprefs_sqlite_write_lock"


def _write_lock(engine: Engine) -> threading.Lock:
    key = str(engine.url)
    with _WRITE_LOCKS_GUARD:
        return _WRITE_LOCKS.setdefault(key, threading.Lock())


def begin_write(session: Session) -> None:
    """Start the session's transaction as a writer. Call before the first statement of a
    read-then-write transaction.

    SQLite has one writer at a time. Threads of this process queue on a lock for it, because
    SQLite's own busy handler polls with sleeps of up to 100 ms and, with dozens of waiting
    request threads, leaves the lock idle most of the time; between processes busy_timeout still
    applies. On PostgreSQL this only starts the transaction: row locks do the rest.
    """
    if session.in_transaction():
        session.commit()
    bind = session.get_bind()
    if bind.dialect.name != "sqlite":
        session.connection()
        return
    lock = _write_lock(bind.engine if isinstance(bind, Connection) else bind)
    lock.acquire()
    session.info[_HELD_LOCK] = lock
    try:
        session.connection(execution_options={WRITE_OPTION: True})
    except BaseException:
        session.info.pop(_HELD_LOCK, None)
        lock.release()
        raise


@event.listens_for(Session, "after_transaction_end")
def _release_write_lock(session: Session, transaction: SessionTransaction) -> None:
    if transaction.parent is None and _HELD_LOCK in session.info:
        session.info.pop(_HELD_LOCK).release()


class Database:
    """The engine and session factory of one process.

    ``immediate_transactions`` is for worker processes on SQLite: their code reads a row and then
    writes it in many small sessions, and a deferred transaction that does so while the API
    commits labels fails at once with "database is locked" (SQLITE_BUSY_SNAPSHOT) instead of
    waiting. Beginning every transaction as a writer makes it wait on busy_timeout; worker
    sessions are short, so the API's writers wait milliseconds. The API keeps deferred
    transactions and marks its read-then-write ones with :func:`begin_write`.
    """

    def __init__(self, settings: Settings, *, immediate_transactions: bool = False) -> None:
        self.engine = create_db_engine(
            settings.database_url,
            sqlite_synchronous=settings.sqlite_synchronous,
            pool_size=settings.database_pool_size,
            pool_timeout=settings.database_pool_timeout,
            immediate_transactions=immediate_transactions,
        )
        self.sessions = make_session_factory(self.engine)

    @contextmanager
    def session(self) -> Iterator[Session]:
        with self.sessions() as session:
            yield session

    def dispose(self) -> None:
        self.engine.dispose()
