"""What workers call: claim a run, renew its lease, report points and frames, store and fetch
checkpoints, and finish an attempt. Every route needs a worker token."""

import hashlib
import secrets
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse
from starlette.concurrency import run_in_threadpool

from backend import queue
from backend.context import ERRORS, Ctx, RunId, Worker, not_found
from backend.live import run_topics
from backend.schemas import (
    MAX_INT,
    ClaimedRun,
    ClaimIn,
    ClaimOut,
    FinishIn,
    HeartbeatIn,
    HeartbeatOut,
    ReportIn,
    ReportOut,
    RunOut,
)
from db.models import RunStatus

router = APIRouter(tags=["worker"])
STALE = {**ERRORS, 409: {"description": "Stale attempt"}}


@router.post("/api/worker/claim", response_model=ClaimOut, responses=ERRORS)
def claim(body: ClaimIn, _: Worker, ctx: Ctx) -> ClaimOut:
    """Take the oldest queued run (atomically); ``run`` is null when none is queued."""
    claimed = queue.claim(ctx.db, body.worker_id, ctx.settings.lease_s)
    if claimed is None:
        return ClaimOut(run=None)
    ctx.publish_status(claimed)
    return ClaimOut(
        run=ClaimedRun(
            id=claimed.id,
            attempt=claimed.attempt,
            algo=claimed.algo,
            scenario=claimed.scenario,
            seed=claimed.seed,
            config=claimed.config,
            lease_s=ctx.settings.lease_s,
            checkpoint_episode=claimed.checkpoint_episode,
        )
    )


@router.post("/api/worker/runs/{run_id}/heartbeat", response_model=HeartbeatOut, responses=STALE)
def heartbeat(run_id: RunId, body: HeartbeatIn, _: Worker, ctx: Ctx) -> HeartbeatOut:
    """Renew the lease of a running attempt."""
    return HeartbeatOut(
        lease_expires_at=queue.heartbeat(ctx.db, run_id, body.attempt, ctx.settings.lease_s)
    )


@router.post("/api/worker/runs/{run_id}/report", response_model=ReportOut, responses=STALE)
def report(run_id: RunId, body: ReportIn, _: Worker, ctx: Ctx) -> ReportOut:
    """A batch of metric points and trajectory frames; re-sending a batch is harmless."""
    points = [(p.step, p.values) for p in body.points]
    frames = [(f.episode, f.frames) for f in body.frames]
    stored = queue.report(ctx.db, run_id, body.attempt, points, frames, ctx.settings.lease_s)
    if stored.points or stored.frames:
        with ctx.db.read() as session:
            run = queue.get_run(session, run_id)
        topics = run_topics(run_id, run.experiment_id)
        if stored.points:
            ctx.hub.publish(
                topics,
                {
                    "type": "points",
                    "run_id": run_id,
                    "points": stored.points,
                    "episodes_done": run.episodes_done,
                },
            )
        for episode, episode_frames in stored.frames:
            ctx.hub.publish(
                topics,
                {"type": "frames", "run_id": run_id, "episode": episode, "frames": episode_frames},
            )
    return ReportOut(stored=stored.count)


@router.put(
    "/api/worker/runs/{run_id}/checkpoint",
    status_code=201,
    responses={**ERRORS, 409: {"description": "Stale attempt, or ahead of the points"}},
)
async def upload_checkpoint(
    run_id: RunId,
    request: Request,
    _: Worker,
    ctx: Ctx,
    attempt: Annotated[int, Query(ge=1)],
    episode: Annotated[int, Query(ge=0, le=MAX_INT)],
) -> dict[str, Any]:
    """The raw bytes of a checkpoint (stored as a file; the server never loads it)."""
    data_dir = ctx.settings.data_dir
    incoming = data_dir / "checkpoints" / "incoming"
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
        ctx.db,
        data_dir,
        run_id,
        attempt,
        episode,
        upload,
        hasher.hexdigest(),
        size,
    )
    return {"episode": record.episode, "size": record.size, "sha256": record.sha256}


@router.get("/api/worker/runs/{run_id}/checkpoint", responses=ERRORS, response_class=FileResponse)
def download_checkpoint(run_id: RunId, _: Worker, ctx: Ctx) -> FileResponse:
    """The run's latest checkpoint, for the worker that resumes it."""
    record = queue.latest_checkpoint(ctx.db, run_id)
    if record is None:
        raise not_found(f"checkpoint of run {run_id}")
    return FileResponse(ctx.settings.data_dir / record.path, media_type="application/octet-stream")


@router.post("/api/worker/runs/{run_id}/finish", response_model=RunOut, responses=STALE)
def finish(run_id: RunId, body: FinishIn, _: Worker, ctx: Ctx) -> RunOut:
    """The attempt's end: succeeded, or failed (re-queued while attempts remain)."""
    run = queue.finish(
        ctx.db,
        run_id,
        body.attempt,
        RunStatus(body.status),
        body.reason,
        body.retryable,
        body.summary,
    )
    ctx.publish_status(run)
    return RunOut.of(run)
