"""The FastAPI app: REST API, worker endpoints, live WebSockets, share links, the front end.

``create_app(settings)`` builds everything from the settings; nothing is global, so tests
start as many independent servers as they like. The backend never trains: workers claim runs
through ``/api/worker/*`` and report back here, and this process is the database's only
writer (shared/design.md §1). The routes live in ``backend/routes/``, one module per area;
what they share is the ``AppContext`` of ``backend/context.py``.
"""

import asyncio
import contextlib
from collections.abc import AsyncIterator

from fastapi import FastAPI, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

import swarmdeck
from backend import auth, queue
from backend.context import AppContext
from backend.limits import BodyLimit, FailureLimiter
from backend.live import Hub
from backend.routes import API_ROUTERS, frontend
from backend.runconfig import ConfigError
from backend.settings import Settings
from db import Database, default_url, upgrade


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings.from_env()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    db = Database(settings.database_url or default_url(settings.data_dir))
    upgrade(db)
    tokens = auth.ensure_tokens(db, settings.data_dir, settings.user_token, settings.worker_token)
    # A restart must not cost the runs whose workers kept retrying: fresh leases for them,
    # and uploads that the last process was receiving when it died are discarded.
    queue.extend_leases(db, settings.lease_s)
    for partial in (settings.data_dir / "checkpoints" / "incoming").glob("*.partial"):
        partial.unlink(missing_ok=True)
    ctx = AppContext(
        settings=settings,
        db=db,
        hub=Hub(),
        limiter=FailureLimiter(settings.max_token_failures, 60.0),
    )

    async def sweeper() -> None:
        while True:
            await asyncio.sleep(settings.sweep_interval_s)
            try:
                changed = await run_in_threadpool(queue.sweep, db)
            except Exception as error:  # a transient database error must not end sweeping
                print(f"sweeper: {error!r}", flush=True)
                continue
            for run in changed:
                ctx.publish_status(run)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        ctx.hub.bind(asyncio.get_running_loop())
        task = asyncio.create_task(sweeper())
        yield
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        db.dispose()

    app = FastAPI(
        title="swarmdeck",
        version=swarmdeck.__version__,
        description="Queue multi-UAV training runs, watch them live, compare and share them. "
        "Every route but /api/health needs `Authorization: Bearer <token>`.",
        lifespan=lifespan,
    )
    app.state.ctx = ctx
    app.state.settings = settings
    app.state.db = db
    app.state.hub = ctx.hub
    app.state.tokens = tokens
    app.add_middleware(
        BodyLimit, json_limit=settings.max_body_bytes, upload_limit=settings.max_checkpoint_bytes
    )
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "PUT", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
        )
    _add_error_handlers(app)
    for router in API_ROUTERS:
        app.include_router(router)
    if (settings.frontend_dir / "assets").is_dir():
        app.mount("/assets", StaticFiles(directory=settings.frontend_dir / "assets"), name="assets")
    app.include_router(frontend.router)
    return app


def _add_error_handlers(app: FastAPI) -> None:
    """Every error as JSON with a ``detail``; a validation error names the field."""

    @app.exception_handler(ConfigError)
    async def _config_error(_: Request, error: ConfigError) -> JSONResponse:
        return JSONResponse({"detail": error.detail()}, status_code=422)

    @app.exception_handler(queue.NotFoundError)
    async def _missing(_: Request, error: queue.NotFoundError) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=404)

    @app.exception_handler(queue.ConflictError)
    async def _conflict(_: Request, error: queue.ConflictError) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=409)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, error: StarletteHTTPException) -> Response:
        headers = dict(error.headers or {})
        if error.status_code == 400 and "parsing the body" in str(error.detail):
            detail = [
                {"loc": ["body"], "msg": "the body is not valid JSON", "type": "json_invalid"}
            ]
            return JSONResponse({"detail": detail}, status_code=422)
        if error.status_code == 405:
            headers["Allow"] = ", ".join(sorted(frontend.allowed_methods(request)))
        return JSONResponse(
            {"detail": error.detail}, status_code=error.status_code, headers=headers
        )

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, error: RequestValidationError) -> JSONResponse:
        errors = [
            {"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")), "type": e.get("type")}
            for e in error.errors()[:20]
        ]
        return JSONResponse({"detail": errors}, status_code=422)
