"""The FastAPI app: REST API, worker endpoints, live WebSockets, share links, the front end.

``create_app(settings)`` builds everything from the settings; nothing is global, so tests
start as many independent servers as they like. The backend never trains: workers claim runs
through ``/api/worker/*`` and report back here, and this process is the database's only
writer (shared/design.md §1).
"""

import asyncio
import contextlib
import csv
import hashlib
import io
import secrets
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Annotated, Any

import numpy as np
from fastapi import (
    Depends,
    FastAPI,
    HTTPException,
    Query,
    Request,
    Response,
    WebSocket,
    WebSocketDisconnect,
)
from fastapi import (
    Path as PathParam,
)
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, PlainTextResponse
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles
from sqlalchemy import func, select
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

import swarmdeck
from backend import auth, queue
from backend.auth import Principal
from backend.limits import BodyLimit, FailureLimiter
from backend.live import Hub, run_topics
from backend.runconfig import ConfigError, resolve, schemas
from backend.schemas import (
    MAX_INT,
    ClaimedRun,
    ClaimIn,
    ClaimOut,
    ConfigSchemas,
    EventOut,
    ExperimentCreate,
    ExperimentOut,
    ExperimentPage,
    FinishIn,
    Health,
    HeartbeatIn,
    HeartbeatOut,
    MetricsOut,
    ReportIn,
    ReportOut,
    RunCreate,
    RunDetail,
    RunOut,
    RunPage,
    Series,
    ShareCreate,
    ShareOut,
    TrajectoriesOut,
    TrajectoryOut,
    ViewerIn,
    WhoAmI,
)
from backend.settings import Settings
from db import Database, default_url, upgrade
from db.models import (
    Experiment,
    MetricPoint,
    Run,
    RunEvent,
    RunStatus,
    ShareLink,
    TrajectoryFrame,
)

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


def _not_found(what: str) -> HTTPException:
    return HTTPException(404, f"{what} not found")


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
    hub = Hub()
    limiter = FailureLimiter(settings.max_token_failures, 60.0)
    sockets_per_token: dict[str, int] = {}
    viewers: dict[int, tuple[str, float]] = {}  # run id -> (viewer URL, expiry), in memory

    async def sweeper() -> None:
        while True:
            await asyncio.sleep(settings.sweep_interval_s)
            try:
                changed = await run_in_threadpool(queue.sweep, db)
            except Exception as error:  # a transient database error must not end sweeping
                print(f"sweeper: {error!r}", flush=True)
                continue
            for run in changed:
                _publish_status(run)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        hub.bind(asyncio.get_running_loop())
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
    app.state.settings = settings
    app.state.db = db
    app.state.hub = hub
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

    @app.exception_handler(ConfigError)
    async def _config_error(_: Request, error: ConfigError) -> JSONResponse:
        return JSONResponse({"detail": error.detail()}, status_code=422)

    @app.exception_handler(queue.NotFoundError)
    async def _missing(_: Request, error: queue.NotFoundError) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=404)

    @app.exception_handler(queue.ConflictError)
    async def _conflict(_: Request, error: queue.ConflictError) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=409)

    def allowed_methods(request: Request) -> set[str]:
        """Every method the API routes of this path take. (Starlette's own Allow names only
        the first route whose path matched, and GET and POST live on separate routes.)"""
        allowed: set[str] = set()
        for route in app.router.routes:
            match, _ = route.matches({**request.scope, "method": "__none__"})
            if match is not Match.NONE and isinstance(route, APIRoute) and route.include_in_schema:
                allowed |= route.methods or set()
        return allowed

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, error: StarletteHTTPException) -> Response:
        headers = dict(error.headers or {})
        if error.status_code == 400 and "parsing the body" in str(error.detail):
            detail = [
                {"loc": ["body"], "msg": "the body is not valid JSON", "type": "json_invalid"}
            ]
            return JSONResponse({"detail": detail}, status_code=422)
        if error.status_code == 405:
            headers["Allow"] = ", ".join(sorted(allowed_methods(request)))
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

    # ---------------------------------------------------------------------- auth deps
    def client_of(connection: Request | WebSocket) -> str:
        return connection.client.host if connection.client else "unknown"

    def check_token(client: str, token: str) -> Principal | None:
        """The token's principal; unknown tokens count toward the client's failure limit."""
        wait = limiter.blocked(client)
        if wait:
            raise HTTPException(
                429, "too many unknown tokens from this address", {"Retry-After": f"{wait:.0f}"}
            )
        found = auth.resolve(db, token)
        if found is None:
            limiter.fail(client)
        return found

    def principal(request: Request) -> Principal:
        header = request.headers.get("authorization", "")
        scheme, _, token = header.partition(" ")
        if scheme.lower() != "bearer" or not token.strip():
            raise HTTPException(401, "missing bearer token", {"WWW-Authenticate": "Bearer"})
        found = check_token(client_of(request), token.strip())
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

    def visible_run(who: Principal, run: Run) -> None:
        if who.kind == "share" and run.experiment_id != who.experiment_id:
            raise _not_found(f"run {run.id}")

    def load_run(who: Principal, run_id: int) -> Run:
        with db.read() as session:
            run = queue.get_run(session, run_id)
        visible_run(who, run)
        return run

    def _publish_status(run: Run) -> None:
        hub.publish(
            run_topics(run.id, run.experiment_id),
            {"type": "status", "run": RunOut.of(run).model_dump(mode="json")},
        )

    # ---------------------------------------------------------------------- health, schema
    @app.get("/api/health", response_model=Health, tags=["meta"])
    def health() -> Health:
        """Liveness and the database in use (no token needed)."""
        with db.read() as session:
            session.execute(select(1))
        return Health(
            status="ok",
            database="sqlite" if db.is_sqlite else "postgresql",
            version=swarmdeck.__version__,
        )

    @app.get("/api/schema", response_model=ConfigSchemas, tags=["meta"], responses=ERRORS)
    def config_schema(_: Reader) -> ConfigSchemas:
        """JSON schemas of every algorithm's and the environment's config fields, and the
        named scenarios: what the launch form is generated from."""
        return ConfigSchemas(**schemas())

    @app.get("/api/whoami", response_model=WhoAmI, tags=["meta"], responses=ERRORS)
    def whoami(who: Who) -> WhoAmI:
        """What this token may do: ``user`` (read, write), ``share`` (read one experiment)."""
        return WhoAmI(kind=who.kind, experiment_id=who.experiment_id, can_write=who.can_write)

    # ---------------------------------------------------------------------- runs
    def _new_run(
        session: Any, body: RunCreate, experiment_id: int | None, where: tuple[str, ...] = ()
    ) -> Run:
        resolved, episodes = resolve(
            body.algo, body.scenario, body.config, settings.max_run_cost, where
        )
        return queue.create_run(
            session,
            algo=body.algo,
            scenario=body.scenario,
            seed=body.seed,
            config=body.config,
            resolved=resolved,
            total_episodes=episodes,
            max_attempts=settings.max_attempts,
            experiment_id=experiment_id,
        )

    @app.post(
        "/api/runs",
        status_code=201,
        response_model=RunOut,
        tags=["runs"],
        responses={**ERRORS, 422: {"description": "Invalid config; detail names the field"}},
    )
    def create_run(body: RunCreate, _: Writer) -> RunOut:
        """Queue one run: algorithm + scenario + seed + config overrides."""
        resolve(body.algo, body.scenario, body.config, settings.max_run_cost)  # before writing
        with db.write() as session:
            if (
                body.experiment_id is not None
                and session.get(Experiment, body.experiment_id) is None
            ):
                raise _not_found(f"experiment {body.experiment_id}")
            run = _new_run(session, body, body.experiment_id)
            out = RunOut.of(run)
        hub.publish(
            run_topics(out.id, out.experiment_id),
            {"type": "status", "run": out.model_dump(mode="json")},
        )
        return out

    @app.get("/api/runs", response_model=RunPage, tags=["runs"], responses=ERRORS)
    def list_runs(
        who: Reader,
        status: RunStatus | None = None,
        algo: Annotated[str | None, Query(max_length=32)] = None,
        scenario: Annotated[str | None, Query(max_length=64)] = None,
        experiment_id: Annotated[int | None, Query(ge=1, le=MAX_INT)] = None,
        limit: Annotated[int, Query(ge=1, le=1000)] = 100,
        offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
    ) -> RunPage:
        """Runs, newest first, filtered by status, algorithm, scenario or experiment."""
        if who.kind == "share":
            if experiment_id not in (None, who.experiment_id):
                raise _not_found(f"experiment {experiment_id}")
            experiment_id = who.experiment_id
        query = select(Run)
        if status is not None:
            query = query.where(Run.status == status)
        if algo is not None:
            query = query.where(Run.algo == algo)
        if scenario is not None:
            query = query.where(Run.scenario == scenario)
        if experiment_id is not None:
            query = query.where(Run.experiment_id == experiment_id)
        with db.read() as session:
            total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
            runs = session.scalars(
                query.order_by(Run.created_at.desc(), Run.id.desc()).limit(limit).offset(offset)
            ).all()
            return RunPage(
                items=[RunOut.of(r) for r in runs], total=total, limit=limit, offset=offset
            )

    @app.get("/api/runs/{run_id}", response_model=RunDetail, tags=["runs"], responses=ERRORS)
    def get_run(run_id: RunId, who: Reader) -> RunDetail:
        """One run with its resolved config and every status transition."""
        with db.read() as session:
            run = queue.get_run(session, run_id)
            visible_run(who, run)
            events = session.scalars(
                select(RunEvent).where(RunEvent.run_id == run_id).order_by(RunEvent.id)
            ).all()
            viewer = viewers.get(run_id)
            return RunDetail(
                **RunOut.of(run).model_dump(),
                viewer_url=viewer[0] if viewer and viewer[1] > time.time() else None,
                resolved_config=run.resolved_config,
                events=[
                    EventOut(
                        at=e.at,
                        from_status=e.from_status,
                        to_status=e.to_status,
                        attempt=e.attempt,
                        reason=e.reason,
                    )
                    for e in events
                ],
            )

    @app.post(
        "/api/runs/{run_id}/cancel",
        response_model=RunOut,
        tags=["runs"],
        responses={**ERRORS, 409: {"description": "The run already ended"}},
    )
    def cancel_run(run_id: RunId, _: Writer) -> RunOut:
        """Cancel a queued or running run; a running one's worker stops at its next call."""
        run = queue.cancel(db, run_id)
        _publish_status(run)
        return RunOut.of(run)

    @app.post(
        "/api/runs/{run_id}/retry",
        response_model=RunOut,
        tags=["runs"],
        responses={**ERRORS, 409: {"description": "The run is not failed or cancelled"}},
    )
    def retry_run(run_id: RunId, _: Writer) -> RunOut:
        """Queue a failed or cancelled run again (it resumes from its last checkpoint)."""
        run = queue.retry(db, run_id, settings.max_attempts)
        _publish_status(run)
        return RunOut.of(run)

    @app.delete(
        "/api/runs/{run_id}",
        status_code=204,
        tags=["runs"],
        responses={**ERRORS, 409: {"description": "The run is running"}},
    )
    def delete_run(run_id: RunId, _: Writer) -> Response:
        """Delete a run that is not running, with its points, frames and checkpoints."""
        queue.delete_run(db, settings.data_dir, run_id)
        return Response(status_code=204)

    @app.put("/api/runs/{run_id}/viewer", status_code=204, tags=["runs"], responses=ERRORS)
    def register_viewer(run_id: RunId, body: ViewerIn, who: Writer) -> Response:
        """A `swarmdeck view` of this run says where it listens, so the dashboard can link to
        it; it renews this every few seconds, and the link lapses after VIEWER_TTL_S."""
        load_run(who, run_id)
        now = time.time()
        for stale in [k for k, (_, expiry) in viewers.items() if expiry <= now]:
            del viewers[stale]
        viewers[run_id] = (body.url.rstrip("/"), now + VIEWER_TTL_S)
        return Response(status_code=204)

    @app.delete("/api/runs/{run_id}/viewer", status_code=204, tags=["runs"], responses=ERRORS)
    def unregister_viewer(run_id: RunId, who: Writer) -> Response:
        """The viewer stopped: the dashboard's link goes."""
        load_run(who, run_id)
        viewers.pop(run_id, None)
        return Response(status_code=204)

    # ---------------------------------------------------------------------- metrics
    def _series(run_id: int, names: list[str] | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        query = select(MetricPoint.series, MetricPoint.step, MetricPoint.value).where(
            MetricPoint.run_id == run_id
        )
        if names:
            query = query.where(MetricPoint.series.in_(names))
        out: dict[str, tuple[list[int], list[float]]] = {}
        with db.read() as session:
            for series, step, value in session.execute(
                query.order_by(MetricPoint.series, MetricPoint.step)
            ):
                steps, values = out.setdefault(series, ([], []))
                steps.append(step)
                values.append(np.nan if value is None else value)
        return {
            k: (np.asarray(s, dtype=np.int64), np.asarray(v, dtype=np.float64))
            for k, (s, v) in out.items()
        }

    @app.get(
        "/api/runs/{run_id}/metrics", response_model=MetricsOut, tags=["metrics"], responses=ERRORS
    )
    def metrics(
        run_id: RunId,
        who: Reader,
        series: Annotated[
            str | None,
            Query(
                max_length=2000,
                pattern=r"^[a-z0-9_,]*$",
                description="Comma-separated series names",
            ),
        ] = None,
        max_points: Annotated[int, Query(ge=10, le=100_000)] = 2000,
    ) -> MetricsOut:
        """Series of a run, each downsampled on the server to at most ``max_points`` with
        MinMax-LTTB (the extremes are kept)."""
        from backend.downsample import downsample

        load_run(who, run_id)
        names = [s for s in series.split(",") if s] if series else None
        out = {}
        for name, (steps, values) in _series(run_id, names).items():
            keep = downsample(steps, values, max_points)
            out[name] = Series(
                step=steps[keep].tolist(),
                value=[None if np.isnan(v) else float(v) for v in values[keep]],
                points=len(steps),
            )
        return MetricsOut(run_id=run_id, series=out)

    @app.get("/api/runs/{run_id}/metrics.json", tags=["metrics"], responses=ERRORS)
    def metrics_json(run_id: RunId, who: Reader) -> Response:
        """Every stored point of every series, in full."""
        load_run(who, run_id)
        data = {
            name: {
                "step": steps.tolist(),
                "value": [None if np.isnan(v) else float(v) for v in values],
            }
            for name, (steps, values) in _series(run_id, None).items()
        }
        return JSONResponse(
            {"run_id": run_id, "series": data},
            headers={"Content-Disposition": f'attachment; filename="run-{run_id}-metrics.json"'},
        )

    @app.get(
        "/api/runs/{run_id}/metrics.csv",
        tags=["metrics"],
        responses=ERRORS,
        response_class=PlainTextResponse,
    )
    def metrics_csv(run_id: RunId, who: Reader) -> Response:
        """Every stored point, one row per step, one column per series."""
        load_run(who, run_id)
        table = _series(run_id, None)
        names = sorted(table)
        rows: dict[int, dict[str, float]] = {}
        for name in names:
            steps, values = table[name]
            for step, value in zip(steps.tolist(), values.tolist(), strict=True):
                rows.setdefault(step, {})[name] = value
        buffer = io.StringIO()
        out = csv.writer(buffer)
        out.writerow(["episode", *names])
        for step in sorted(rows):
            row = rows[step]
            out.writerow(
                [step, *("" if np.isnan(row.get(n, np.nan)) else repr(row[n]) for n in names)]
            )
        return Response(
            buffer.getvalue(),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="run-{run_id}-metrics.csv"'},
        )

    @app.get(
        "/api/runs/{run_id}/trajectories",
        response_model=TrajectoriesOut,
        tags=["metrics"],
        responses=ERRORS,
    )
    def trajectories(
        run_id: RunId,
        who: Reader,
        episode: Annotated[int | None, Query(ge=0, le=MAX_INT)] = None,
        last: Annotated[int, Query(ge=0, le=50)] = 1,
    ) -> TrajectoriesOut:
        """Stored episodes of environment 0 for playback: one ``episode``, or the ``last`` N."""
        load_run(who, run_id)
        with db.read() as session:
            episodes = list(
                session.scalars(
                    select(TrajectoryFrame.episode)
                    .where(TrajectoryFrame.run_id == run_id)
                    .order_by(TrajectoryFrame.episode)
                )
            )
            query = select(TrajectoryFrame).where(TrajectoryFrame.run_id == run_id)
            if episode is not None:
                query = query.where(TrajectoryFrame.episode == episode)
            else:
                query = query.order_by(TrajectoryFrame.episode.desc()).limit(last)
            rows = session.scalars(query).all()
            items = sorted(
                (
                    TrajectoryOut(episode=r.episode, attempt=r.attempt, frames=r.frames)
                    for r in rows
                ),
                key=lambda t: t.episode,
            )
        if episode is not None and not items:
            raise _not_found(f"episode {episode} of run {run_id}")
        return TrajectoriesOut(run_id=run_id, episodes=episodes, trajectories=items)

    # ---------------------------------------------------------------------- experiments
    @app.post(
        "/api/experiments",
        status_code=201,
        response_model=ExperimentOut,
        tags=["experiments"],
        responses={**ERRORS, 422: {"description": "Invalid config; detail names the field"}},
    )
    def create_experiment(body: ExperimentCreate, _: Writer) -> ExperimentOut:
        """A grid of runs: every algorithm x every seed, on one scenario and config."""
        for algo in body.algos:  # validate everything before writing anything
            resolve(algo, body.scenario, body.config, settings.max_run_cost)
        if len(set(body.algos)) != len(body.algos) or len(set(body.seeds)) != len(body.seeds):
            raise ConfigError(("algos",), "algos and seeds must not repeat")
        now = time.time()
        with db.write() as session:
            experiment = Experiment(
                name=body.name, scenario=body.scenario, config=body.config, created_at=now
            )
            session.add(experiment)
            session.flush()
            runs = [
                _new_run(
                    session,
                    RunCreate(algo=algo, scenario=body.scenario, seed=seed, config=body.config),
                    experiment.id,
                )
                for algo in body.algos
                for seed in body.seeds
            ]
            return ExperimentOut.of(experiment, runs)

    @app.get(
        "/api/experiments", response_model=ExperimentPage, tags=["experiments"], responses=ERRORS
    )
    def list_experiments(
        who: Reader,
        limit: Annotated[int, Query(ge=1, le=500)] = 50,
        offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
    ) -> ExperimentPage:
        """Experiments, newest first, each with its runs."""
        query = select(Experiment)
        if who.kind == "share":
            query = query.where(Experiment.id == who.experiment_id)
        with db.read() as session:
            total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
            experiments = session.scalars(
                query.order_by(Experiment.id.desc()).limit(limit).offset(offset)
            ).all()
            ids = [e.id for e in experiments]
            runs: dict[int, list[Run]] = {i: [] for i in ids}
            for run in session.scalars(
                select(Run).where(Run.experiment_id.in_(ids)).order_by(Run.id)
            ):
                runs[run.experiment_id or 0].append(run)
            items = [ExperimentOut.of(e, runs[e.id]) for e in experiments]
        return ExperimentPage(items=items, total=total, limit=limit, offset=offset)

    @app.get(
        "/api/experiments/{experiment_id}",
        response_model=ExperimentOut,
        tags=["experiments"],
        responses=ERRORS,
    )
    def get_experiment(experiment_id: ExperimentId, who: Reader) -> ExperimentOut:
        if who.kind == "share" and who.experiment_id != experiment_id:
            raise _not_found(f"experiment {experiment_id}")
        with db.read() as session:
            experiment = session.get(Experiment, experiment_id)
            if experiment is None:
                raise _not_found(f"experiment {experiment_id}")
            runs = session.scalars(
                select(Run).where(Run.experiment_id == experiment_id).order_by(Run.id)
            ).all()
            return ExperimentOut.of(experiment, list(runs))

    @app.post(
        "/api/experiments/{experiment_id}/share",
        status_code=201,
        response_model=ShareOut,
        tags=["experiments"],
        responses=ERRORS,
    )
    def share(experiment_id: ExperimentId, _: Writer, body: ShareCreate | None = None) -> ShareOut:
        """A read-only link to this experiment; its token reads the experiment and its runs,
        until revoked or, with ``expires_in_s``, until it expires."""
        token = auth.new_token()
        now = time.time()
        expires = now + body.expires_in_s if body and body.expires_in_s else None
        with db.write() as session:
            if session.get(Experiment, experiment_id) is None:
                raise _not_found(f"experiment {experiment_id}")
            session.add(
                ShareLink(
                    experiment_id=experiment_id,
                    token_hash=auth.digest(token),
                    created_at=now,
                    revoked=False,
                    expires_at=expires,
                )
            )
        return ShareOut(token=token, url=f"{settings.base_url}/s/{token}", expires_at=expires)

    @app.delete(
        "/api/experiments/{experiment_id}/share/{token}",
        status_code=204,
        tags=["experiments"],
        responses=ERRORS,
    )
    def revoke_share(
        experiment_id: ExperimentId, token: Annotated[str, PathParam(max_length=100)], _: Writer
    ) -> Response:
        """Revoke a share link: its token stops working at once."""
        with db.write() as session:
            link = session.scalars(
                select(ShareLink).where(
                    ShareLink.token_hash == auth.digest(token),
                    ShareLink.experiment_id == experiment_id,
                )
            ).first()
            if link is None:
                raise _not_found("share link")
            link.revoked = True
        return Response(status_code=204)

    # ---------------------------------------------------------------------- workers
    @app.post("/api/worker/claim", response_model=ClaimOut, tags=["worker"], responses=ERRORS)
    def claim(body: ClaimIn, _: Worker) -> ClaimOut:
        """Take the oldest queued run (atomically); ``run`` is null when none is queued."""
        claimed = queue.claim(db, body.worker_id, settings.lease_s)
        if claimed is None:
            return ClaimOut(run=None)
        _publish_status(claimed)
        return ClaimOut(
            run=ClaimedRun(
                id=claimed.id,
                attempt=claimed.attempt,
                algo=claimed.algo,
                scenario=claimed.scenario,
                seed=claimed.seed,
                config=claimed.config,
                lease_s=settings.lease_s,
                checkpoint_episode=claimed.checkpoint_episode,
            )
        )

    @app.post(
        "/api/worker/runs/{run_id}/heartbeat",
        response_model=HeartbeatOut,
        tags=["worker"],
        responses={**ERRORS, 409: {"description": "Stale attempt"}},
    )
    def heartbeat(run_id: RunId, body: HeartbeatIn, _: Worker) -> HeartbeatOut:
        """Renew the lease of a running attempt."""
        return HeartbeatOut(
            lease_expires_at=queue.heartbeat(db, run_id, body.attempt, settings.lease_s)
        )

    @app.post(
        "/api/worker/runs/{run_id}/report",
        response_model=ReportOut,
        tags=["worker"],
        responses={**ERRORS, 409: {"description": "Stale attempt"}},
    )
    def report(run_id: RunId, body: ReportIn, _: Worker) -> ReportOut:
        """A batch of metric points and trajectory frames; re-sending a batch is harmless."""
        points = [(p.step, p.values) for p in body.points]
        frames = [(f.episode, f.frames) for f in body.frames]
        stored = queue.report(db, run_id, body.attempt, points, frames, settings.lease_s)
        if stored.points or stored.frames:
            with db.read() as session:
                run = queue.get_run(session, run_id)
            topics = run_topics(run_id, run.experiment_id)
            if stored.points:
                hub.publish(
                    topics,
                    {
                        "type": "points",
                        "run_id": run_id,
                        "points": stored.points,
                        "episodes_done": run.episodes_done,
                    },
                )
            for episode, episode_frames in stored.frames:
                hub.publish(
                    topics,
                    {
                        "type": "frames",
                        "run_id": run_id,
                        "episode": episode,
                        "frames": episode_frames,
                    },
                )
        return ReportOut(stored=stored.count)

    @app.put(
        "/api/worker/runs/{run_id}/checkpoint",
        status_code=201,
        tags=["worker"],
        responses={**ERRORS, 409: {"description": "Stale attempt, or ahead of the points"}},
    )
    async def upload_checkpoint(
        run_id: RunId,
        request: Request,
        _: Worker,
        attempt: Annotated[int, Query(ge=1)],
        episode: Annotated[int, Query(ge=0, le=MAX_INT)],
    ) -> dict[str, Any]:
        """The raw bytes of a checkpoint (stored as a file; the server never loads it)."""
        incoming = settings.data_dir / "checkpoints" / "incoming"
        incoming.mkdir(parents=True, exist_ok=True)
        upload = incoming / f"{run_id}-{attempt}-{episode}-{secrets.token_hex(8)}.partial"
        hasher, size = hashlib.sha256(), 0
        try:
            with upload.open("wb") as out:
                async for chunk in request.stream():
                    hasher.update(chunk)
                    size += len(chunk)
                    await run_in_threadpool(out.write, chunk)
        except BaseException:
            upload.unlink(missing_ok=True)
            raise
        record = await run_in_threadpool(
            queue.add_checkpoint,
            db,
            settings.data_dir,
            run_id,
            attempt,
            episode,
            upload,
            hasher.hexdigest(),
            size,
        )
        return {"episode": record.episode, "size": record.size, "sha256": record.sha256}

    @app.get(
        "/api/worker/runs/{run_id}/checkpoint",
        tags=["worker"],
        responses=ERRORS,
        response_class=FileResponse,
    )
    def download_checkpoint(run_id: RunId, _: Worker) -> FileResponse:
        """The run's latest checkpoint, for the worker that resumes it."""
        record = queue.latest_checkpoint(db, run_id)
        if record is None:
            raise _not_found(f"checkpoint of run {run_id}")
        return FileResponse(settings.data_dir / record.path, media_type="application/octet-stream")

    @app.post(
        "/api/worker/runs/{run_id}/finish",
        response_model=RunOut,
        tags=["worker"],
        responses={**ERRORS, 409: {"description": "Stale attempt"}},
    )
    def finish(run_id: RunId, body: FinishIn, _: Worker) -> RunOut:
        """The attempt's end: succeeded, or failed (re-queued while attempts remain)."""
        run = queue.finish(
            db,
            run_id,
            body.attempt,
            RunStatus(body.status),
            body.reason,
            body.retryable,
            body.summary,
        )
        _publish_status(run)
        return RunOut.of(run)

    # ---------------------------------------------------------------------- live
    def _origin_allowed(websocket: WebSocket) -> bool:
        origin = websocket.headers.get("origin")
        if origin is None:  # not a browser
            return True
        host = websocket.headers.get("host", "")
        same = origin.split("://", 1)[-1] == host
        return same or origin in settings.cors_origins

    async def _live(
        websocket: WebSocket,
        topics: set[str],
        check: Callable[[Principal], Awaitable[dict[str, Any]]],
    ) -> None:
        if not _origin_allowed(websocket):
            await websocket.close(code=4403, reason="origin not allowed")
            return
        header = websocket.headers.get("authorization", "")
        token = header.partition(" ")[2].strip() or websocket.query_params.get("token", "")
        try:
            who = (
                await run_in_threadpool(check_token, client_of(websocket), token) if token else None
            )
        except HTTPException:
            await websocket.close(code=4429, reason="too many unknown tokens")
            return
        if who is None or who.kind == "worker":
            await websocket.close(code=4401, reason="missing or unknown token")
            return
        try:
            hello = await check(who)
        except (HTTPException, queue.NotFoundError):
            await websocket.close(code=4404, reason="not found")
            return
        key = auth.digest(token)
        if sockets_per_token.get(key, 0) >= settings.max_sockets_per_token:
            await websocket.close(code=4429, reason="too many live connections for this token")
            return
        sockets_per_token[key] = sockets_per_token.get(key, 0) + 1
        subscriber = hub.subscribe(topics)
        try:
            await websocket.accept()

            async def send(message: dict[str, Any]) -> None:
                # A client that stops reading fills the socket; past the timeout it is dropped.
                await asyncio.wait_for(websocket.send_json(message), settings.ws_send_timeout_s)

            await send({"type": "hello", **hello})

            async def drain() -> None:
                while True:
                    batch = await subscriber.next_batch()
                    await send({"type": "batch", "messages": batch})

            async def listen() -> None:
                while True:
                    await websocket.receive_text()  # pings from the client; also sees close

            done, pending = await asyncio.wait(
                [asyncio.create_task(drain()), asyncio.create_task(listen())],
                return_when=asyncio.FIRST_COMPLETED,
            )
            for task in pending:
                task.cancel()
            for task in done:
                with contextlib.suppress(WebSocketDisconnect, RuntimeError, TimeoutError):
                    task.result()
        except (WebSocketDisconnect, TimeoutError):
            pass
        finally:
            hub.unsubscribe(subscriber)
            sockets_per_token[key] -= 1
            if not sockets_per_token[key]:
                del sockets_per_token[key]
            with contextlib.suppress(RuntimeError):
                await websocket.close()

    @app.websocket("/api/runs/{run_id}/live")
    async def run_live(websocket: WebSocket, run_id: RunId) -> None:
        async def check(who: Principal) -> dict[str, Any]:
            run = await run_in_threadpool(load_run, who, run_id)
            return {"run": RunOut.of(run).model_dump(mode="json")}

        await _live(websocket, {f"run:{run_id}"}, check)

    @app.websocket("/api/experiments/{experiment_id}/live")
    async def experiment_live(websocket: WebSocket, experiment_id: ExperimentId) -> None:
        async def check(who: Principal) -> dict[str, Any]:
            experiment = await run_in_threadpool(get_experiment, experiment_id, who)
            return {"experiment": experiment.model_dump(mode="json")}

        await _live(websocket, {f"experiment:{experiment_id}"}, check)

    # ---------------------------------------------------------------------- front end
    index = settings.frontend_dir / "index.html"

    def _page() -> Response:
        if index.exists():
            return FileResponse(index)
        return HTMLResponse(
            "<!doctype html><title>swarmdeck</title><p>The dashboard is not built. "
            "<code>make serve</code> builds it; the API is at <a href='/docs'>/docs</a>.",
            status_code=503,
        )

    if (settings.frontend_dir / "assets").is_dir():
        app.mount("/assets", StaticFiles(directory=settings.frontend_dir / "assets"), name="assets")

    @app.get("/s/{token}", include_in_schema=False)
    def shared_page(token: str, request: Request) -> Response:
        """The dashboard, opened read-only; an unknown, revoked or expired link is a 404."""
        try:
            found = check_token(client_of(request), token) if len(token) <= 100 else None
        except HTTPException as error:
            return JSONResponse({"detail": error.detail}, status_code=429, headers=error.headers)
        if found is None or found.kind != "share":
            return JSONResponse({"detail": "share link not found"}, status_code=404)
        return _page()

    @app.get("/{path:path}", include_in_schema=False)
    def spa(path: str, request: Request) -> Response:
        if path.startswith("api/"):
            allowed = allowed_methods(request)
            if allowed:
                raise HTTPException(
                    405, "Method Not Allowed", {"Allow": ", ".join(sorted(allowed))}
                )
            raise HTTPException(404, "no such API route")
        root = settings.frontend_dir.resolve()
        try:
            candidate = (settings.frontend_dir / path).resolve()
            inside = bool(path) and root in candidate.parents and candidate.is_file()
        except (ValueError, OSError):  # NUL bytes, names too long: not a file of ours
            inside = False
        if inside:
            return FileResponse(candidate)
        return _page()

    return app
