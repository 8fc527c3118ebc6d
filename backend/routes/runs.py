"""Runs: queue, list, inspect, cancel, retry, delete; and the viewer links."""

import time
from typing import Annotated, Any

from fastapi import APIRouter, Query, Response
from sqlalchemy import func, select

from backend import queue
from backend.context import (
    CONFIG_ERRORS,
    ERRORS,
    VIEWER_TTL_S,
    AppContext,
    Ctx,
    Reader,
    RunId,
    Writer,
    not_found,
    visible_run,
)
from backend.live import run_topics
from backend.runconfig import resolve
from backend.schemas import MAX_INT, EventOut, RunCreate, RunDetail, RunOut, RunPage, ViewerIn
from db.models import Experiment, Run, RunEvent, RunStatus

router = APIRouter(tags=["runs"])


def new_run(
    ctx: AppContext,
    session: Any,
    body: RunCreate,
    experiment_id: int | None,
    where: tuple[str, ...] = (),
) -> Run:
    """Validate a run's config and queue it in ``session`` (the caller commits)."""
    resolved, episodes = resolve(
        body.algo, body.scenario, body.config, ctx.settings.max_run_cost, where
    )
    return queue.create_run(
        session,
        algo=body.algo,
        scenario=body.scenario,
        seed=body.seed,
        config=body.config,
        resolved=resolved,
        total_episodes=episodes,
        max_attempts=ctx.settings.max_attempts,
        experiment_id=experiment_id,
    )


@router.post(
    "/api/runs",
    status_code=201,
    response_model=RunOut,
    responses=CONFIG_ERRORS,
)
def create_run(body: RunCreate, _: Writer, ctx: Ctx) -> RunOut:
    """Queue one run: algorithm + scenario + seed + config overrides."""
    resolve(body.algo, body.scenario, body.config, ctx.settings.max_run_cost)  # before writing
    with ctx.db.write() as session:
        if body.experiment_id is not None and session.get(Experiment, body.experiment_id) is None:
            raise not_found(f"experiment {body.experiment_id}")
        run = new_run(ctx, session, body, body.experiment_id)
        out = RunOut.of(run)
    ctx.hub.publish(
        run_topics(out.id, out.experiment_id),
        {"type": "status", "run": out.model_dump(mode="json")},
    )
    return out


@router.get("/api/runs", response_model=RunPage, responses=ERRORS)
def list_runs(
    who: Reader,
    ctx: Ctx,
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
            raise not_found(f"experiment {experiment_id}")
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
    with ctx.db.read() as session:
        total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
        runs = session.scalars(
            query.order_by(Run.created_at.desc(), Run.id.desc()).limit(limit).offset(offset)
        ).all()
        return RunPage(items=[RunOut.of(r) for r in runs], total=total, limit=limit, offset=offset)


@router.get("/api/runs/{run_id}", response_model=RunDetail, responses=ERRORS)
def get_run(run_id: RunId, who: Reader, ctx: Ctx) -> RunDetail:
    """One run with its resolved config and every status transition."""
    with ctx.db.read() as session:
        run = queue.get_run(session, run_id)
        visible_run(who, run)
        events = session.scalars(
            select(RunEvent).where(RunEvent.run_id == run_id).order_by(RunEvent.id)
        ).all()
        viewer = ctx.viewers.get(run_id)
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


@router.post(
    "/api/runs/{run_id}/cancel",
    response_model=RunOut,
    responses={**ERRORS, 409: {"description": "The run already ended"}},
)
def cancel_run(run_id: RunId, _: Writer, ctx: Ctx) -> RunOut:
    """Cancel a queued or running run; a running one's worker stops at its next call."""
    run = queue.cancel(ctx.db, run_id)
    ctx.publish_status(run)
    return RunOut.of(run)


@router.post(
    "/api/runs/{run_id}/retry",
    response_model=RunOut,
    responses={**ERRORS, 409: {"description": "The run is not failed or cancelled"}},
)
def retry_run(run_id: RunId, _: Writer, ctx: Ctx) -> RunOut:
    """Queue a failed or cancelled run again (it resumes from its last checkpoint)."""
    run = queue.retry(ctx.db, run_id, ctx.settings.max_attempts)
    ctx.publish_status(run)
    return RunOut.of(run)


@router.delete(
    "/api/runs/{run_id}",
    status_code=204,
    responses={**ERRORS, 409: {"description": "The run is running"}},
)
def delete_run(run_id: RunId, _: Writer, ctx: Ctx) -> Response:
    """Delete a run that is not running, with its points, frames and checkpoints."""
    queue.delete_run(ctx.db, ctx.settings.data_dir, run_id)
    return Response(status_code=204)


@router.put("/api/runs/{run_id}/viewer", status_code=204, responses=ERRORS)
def register_viewer(run_id: RunId, body: ViewerIn, who: Writer, ctx: Ctx) -> Response:
    """A `swarmdeck view` of this run says where it listens, so the dashboard can link to
    it; it renews this every few seconds, and the link lapses after VIEWER_TTL_S."""
    ctx.load_run(who, run_id)
    now = time.time()
    for stale in [k for k, (_, expiry) in ctx.viewers.items() if expiry <= now]:
        del ctx.viewers[stale]
    ctx.viewers[run_id] = (body.url.rstrip("/"), now + VIEWER_TTL_S)
    return Response(status_code=204)


@router.delete("/api/runs/{run_id}/viewer", status_code=204, responses=ERRORS)
def unregister_viewer(run_id: RunId, who: Writer, ctx: Ctx) -> Response:
    """The viewer stopped: the dashboard's link goes."""
    ctx.load_run(who, run_id)
    ctx.viewers.pop(run_id, None)
    return Response(status_code=204)
