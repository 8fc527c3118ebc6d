"""Engines and sessions: SQLite by default (one WAL file), PostgreSQL by ``DATABASE_URL``.

SQLite settings, chosen for one writer process (the backend) and many readers:
- ``journal_mode=WAL``: readers never block the writer nor the writer the readers.
- ``synchronous=NORMAL``: in WAL mode a commit survives a crash of the process (what the
  fault tests do with SIGKILL) and the file never corrupts; only a power loss can undo the
  last commits. FULL would fsync every commit: measured here, +14-27 % per report and about
  10x per one-row write such as a heartbeat (docs/operations.md). We accept losing the last
  moments of metrics to a power cut.
- ``busy_timeout=10000``: a second process (a migration, a CLI) waits instead of failing.
  One lock skips that wait: the switch of a new file to WAL upgrades a read to a write, and
  SQLite refuses such an upgrade at once, without the busy handler, while another connection
  writes (three servers starting on one new file met it in CI). ``_enter_wal`` retries it.
- ``foreign_keys=ON``: deleting a run deletes its points, frames and events.
Write transactions on SQLite start with ``BEGIN IMMEDIATE`` and are serialised in-process,
so a read-then-write transaction never fails half-way on a lock upgrade.
"""

import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

BUSY_TIMEOUT_S = 10.0
SQLITE_PRAGMAS = (
    "PRAGMA synchronous=NORMAL",
    f"PRAGMA busy_timeout={BUSY_TIMEOUT_S * 1000:.0f}",
    "PRAGMA foreign_keys=ON",
)


def default_url(data_dir: Path) -> str:
    """The SQLite file under the data directory."""
    return f"sqlite:///{(data_dir / 'swarmdeck.db').resolve()}"


def normalise_url(url: str) -> str:
    """``postgresql://`` means psycopg 3 here (the driver the server extra installs)."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix) :]
    return url


def _enter_wal(connection: sqlite3.Connection) -> None:
    """``PRAGMA journal_mode=WAL``, retried for up to ``BUSY_TIMEOUT_S`` while another
    connection holds the write lock."""
    deadline = time.monotonic() + BUSY_TIMEOUT_S
    while True:
        try:
            connection.execute("PRAGMA journal_mode=WAL").fetchall()
            return
        except sqlite3.OperationalError as error:
            if "locked" not in str(error) or time.monotonic() > deadline:
                raise
            time.sleep(0.01)


def _sqlite_engine(url: str, immediate: bool) -> Engine:
    connect_args = {"check_same_thread": False, "timeout": BUSY_TIMEOUT_S}
    engine = create_engine(url, connect_args=connect_args)

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # let SQLAlchemy's BEGIN below take over
        _enter_wal(dbapi_connection)
        cursor = dbapi_connection.cursor()
        for pragma in SQLITE_PRAGMAS:
            cursor.execute(pragma)
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


class Database:
    """The two ways in: ``read()`` sessions and serialised ``write()`` transactions."""

    def __init__(self, url: str) -> None:
        self.url = normalise_url(url)
        self.is_sqlite = self.url.startswith("sqlite")
        if self.is_sqlite:
            self.engine = _sqlite_engine(self.url, immediate=True)
            self.read_engine = _sqlite_engine(self.url, immediate=False)
        else:
            self.engine = create_engine(self.url, pool_size=10, max_overflow=20, pool_pre_ping=True)
            self.read_engine = self.engine
        self._writes = sessionmaker(self.engine, expire_on_commit=False)
        self._reads = sessionmaker(self.read_engine, expire_on_commit=False)
        self._write_lock = threading.Lock() if self.is_sqlite else None

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A transaction that commits on success and rolls back on any exception."""
        if self._write_lock is None:
            with self._writes.begin() as session:
                yield session
            return
        with self._write_lock, self._writes.begin() as session:
            yield session

    @contextmanager
    def read(self) -> Iterator[Session]:
        with self._reads() as session, session.begin():
            yield session

    def dispose(self) -> None:
        self.engine.dispose()
        if self.read_engine is not self.engine:
            self.read_engine.dispose()
