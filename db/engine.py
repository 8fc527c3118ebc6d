"""Engines and sessions: SQLite by default (one WAL file), PostgreSQL by ``DATABASE_URL``.

SQLite settings, chosen for one writer process (the backend) and many readers:
- ``journal_mode=WAL``: readers never block the writer nor the writer the readers.
- ``synchronous=NORMAL``: in WAL mode a commit survives a crash of the process (what the
  fault tests do with SIGKILL) and the file never corrupts; only a power loss can undo the
  last commits. FULL would fsync every commit: measured here, +14-27 % per report and about
  10x per one-row write such as a heartbeat (docs/operations.md). We accept losing the last
  moments of metrics to a power cut.
- ``busy_timeout=10000``: a second process (a migration, a CLI) waits instead of failing.
- ``foreign_keys=ON``: deleting a run deletes its points, frames and events.
Write transactions on SQLite start with ``BEGIN IMMEDIATE`` and are serialised in-process,
so a read-then-write transaction never fails half-way on a lock upgrade.
"""

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

SQLITE_PRAGMAS = (
    "PRAGMA journal_mode=WAL",
    "PRAGMA synchronous=NORMAL",
    "PRAGMA busy_timeout=10000",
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


def _sqlite_engine(url: str, immediate: bool) -> Engine:
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 10})

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # let SQLAlchemy's BEGIN below take over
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
