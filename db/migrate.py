"""Apply the Alembic migrations at start-up, once even when two servers start together.

The whole upgrade runs in one transaction that first takes a lock: ``BEGIN IMMEDIATE`` on
SQLite (the database's write lock), ``pg_advisory_xact_lock`` on PostgreSQL. A second server
starting at the same moment waits on that lock, then finds the schema at head and does
nothing. DDL is transactional on both, so a failed migration leaves the old schema intact.
"""

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import text

from db.engine import Database

MIGRATIONS = Path(__file__).parent / "migrations"
LOCK_KEY = 0x5D_A7_DE_C0  # the advisory lock's key on PostgreSQL


def alembic_config() -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    return config


def head() -> str:
    """The newest revision in the migrations folder."""
    revision = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert revision is not None
    return revision


def current(database: Database) -> str | None:
    with database.engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def upgrade(database: Database) -> bool:
    """Bring the schema to head; True when this call applied a migration."""
    config = alembic_config()
    with database.engine.begin() as connection:
        if not database.is_sqlite:
            connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": LOCK_KEY})
        before = MigrationContext.configure(connection).get_current_revision()
        if before == head():
            return False
        config.attributes["connection"] = connection
        command.upgrade(config, "head")
    return True
