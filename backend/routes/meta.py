"""Health, the config schemas the launch form is built from, and what a token may do."""

from fastapi import APIRouter
from sqlalchemy import select

import swarmdeck
from backend.context import ERRORS, Ctx, Reader, Who
from backend.runconfig import schemas
from backend.schemas import ConfigSchemas, Health, WhoAmI

router = APIRouter(tags=["meta"])


@router.get("/api/health", response_model=Health)
def health(ctx: Ctx) -> Health:
    """Liveness and the database in use (no token needed)."""
    with ctx.db.read() as session:
        session.execute(select(1))
    return Health(
        status="ok",
        database="sqlite" if ctx.db.is_sqlite else "postgresql",
        version=swarmdeck.__version__,
    )


@router.get("/api/schema", response_model=ConfigSchemas, responses=ERRORS)
def config_schema(_: Reader) -> ConfigSchemas:
    """JSON schemas of every algorithm's and the environment's config fields, and the
    named scenarios: what the launch form is generated from."""
    return ConfigSchemas(**schemas())


@router.get("/api/whoami", response_model=WhoAmI, responses=ERRORS)
def whoami(who: Who) -> WhoAmI:
    """What this token may do: ``user`` (read, write), ``share`` (read one experiment)."""
    return WhoAmI(kind=who.kind, experiment_id=who.experiment_id, can_write=who.can_write)
