"""The experiment server's storage: SQLAlchemy 2 models, engines, Alembic migrations.

Only the backend writes through this package (shared/design.md §1); workers never see it.
"""

from db.engine import Database, default_url
from db.migrate import upgrade

__all__ = ["Database", "default_url", "upgrade"]
