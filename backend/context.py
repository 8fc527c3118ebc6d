"""What every route shares: the settings, the database, the live hub, the token limiter and
the in-memory tables; and the FastAPI dependencies that hand them, and the caller's token, to
the routes (``backend/routes/``).

``create_app`` builds one ``AppContext`` per app and keeps it in ``app.state.ctx``, so tests
can start as many independent servers as they like: nothing here is global.
"""

from dataclasses import dataclass, field
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, WebSocket
from fastapi import Path as PathParam

from backend import auth, queue
from backend.auth import Principal
from backend.limits import FailureLimiter
from backend.live import Hub, run_topics
from backend.schemas import MAX_INT, RunOut
from backend.settings import Settings
from db import Database
from db.models import Run

VIEWER_TTL_S = 30.0  # a viewer that stops renewing its link loses it after this
RunId = Annotated[int, PathParam(ge=1, le=MAX_INT, description="A run's id")]
ExperimentId = Annotated[int, PathParam(ge=1, le=MAX_INT, description="An experiment's id")]
ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"description": "Missing or unknown token"},
    403: {"description": "The token may not do this (a share link writing, a user as worker)"},
    404: {"description": "No such run or experiment (or not visible to this token)"},
    413: {"description": "The body is over the size limit"},
    415: {"description": "A body that is not application/json"},
    429: {"description": "Too many unknown tokens from this address; see Retry-After"},
}
#: The routes that validate a run config: ERRORS and the 422 that names the bad field.
CONFIG_ERRORS: dict[int | str, dict[str, Any]] = {
    **ERRORS,
    422: {"description": "Invalid config; detail names the field"},
}


def not_found(what: str) -> HTTPException:
    return HTTPException(404, f"{what} not found")


def client_of(connection: Request | WebSocket) -> str:
    return connection.client.host if connection.client else "unknown"


@dataclass
class AppContext:
    """One app's state. The backend is the database's only writer (shared/design.md §1)."""

    settings: Settings
    db: Database
    hub: Hub
    limiter: FailureLimiter
    sockets_per_token: dict[str, int] = field(default_factory=dict)
    viewers: dict[int, tuple[str, float]] = field(default_factory=dict)
    """run id -> (viewer URL, expiry), in memory: a viewer renews its link every few seconds."""

    def check_token(self, client: str, token: str) -> Principal | None:
        """The token's principal; unknown tokens count toward the client's failure limit."""
        wait = self.limiter.blocked(client)
        if wait:
            raise HTTPException(
                429, "too many unknown tokens from this address", {"Retry-After": f"{wait:.0f}"}
            )
        found = auth.resolve(self.db, token)
        if found is None:
            self.limiter.fail(client)
        return found

    def load_run(self, who: Principal, run_id: int) -> Run:
        with self.db.read() as session:
            run = queue.get_run(session, run_id)
        visible_run(who, run)
        return run

    def publish_status(self, run: Run) -> None:
        self.hub.publish(
            run_topics(run.id, run.experiment_id),
            {"type": "status", "run": RunOut.of(run).model_dump(mode="json")},
        )


def visible_run(who: Principal, run: Run) -> None:
    """A share token sees only its experiment's runs; any other run is a 404 to it."""
    if who.kind == "share" and run.experiment_id != who.experiment_id:
        raise not_found(f"run {run.id}")


# ---------------------------------------------------------------------- dependencies
def context(request: Request) -> AppContext:
    ctx: AppContext = request.app.state.ctx
    return ctx


Ctx = Annotated[AppContext, Depends(context)]


def principal(request: Request, ctx: Ctx) -> Principal:
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise HTTPException(401, "missing bearer token", {"WWW-Authenticate": "Bearer"})
    found = ctx.check_token(client_of(request), token.strip())
    if found is None:
        raise HTTPException(
            401, "unknown, revoked or expired token", {"WWW-Authenticate": "Bearer"}
        )
    return found


Who = Annotated[Principal, Depends(principal)]


def writer(who: Who) -> Principal:
    if who.kind == "share":
        raise HTTPException(403, "a share link is read-only")
    if who.kind != "user":
        raise HTTPException(403, "this route needs a user token")
    return who


def reader(who: Who) -> Principal:
    if who.kind == "worker":
        raise HTTPException(403, "a worker token reads no experiments")
    return who


def worker(who: Who) -> Principal:
    if who.kind != "worker":
        raise HTTPException(403, "this route needs a worker token")
    return who


Writer = Annotated[Principal, Depends(writer)]
Reader = Annotated[Principal, Depends(reader)]
Worker = Annotated[Principal, Depends(worker)]
