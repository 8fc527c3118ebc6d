"""The live WebSockets: a run's, or a whole experiment's, status, points and frames as they
arrive, in batches, with bounded per-client queues (backend.live.Hub)."""

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from typing import Any

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from backend import auth, queue
from backend.auth import Principal
from backend.context import AppContext, ExperimentId, RunId, client_of
from backend.routes.experiments import load_experiment
from backend.schemas import RunOut

router = APIRouter()


def _origin_allowed(ctx: AppContext, websocket: WebSocket) -> bool:
    origin = websocket.headers.get("origin")
    if origin is None:  # not a browser
        return True
    host = websocket.headers.get("host", "")
    same = origin.split("://", 1)[-1] == host
    return same or origin in ctx.settings.cors_origins


async def _live(
    websocket: WebSocket,
    topics: set[str],
    check: Callable[[AppContext, Principal], Awaitable[dict[str, Any]]],
) -> None:
    ctx: AppContext = websocket.app.state.ctx
    settings = ctx.settings
    if not _origin_allowed(ctx, websocket):
        await websocket.close(code=4403, reason="origin not allowed")
        return
    header = websocket.headers.get("authorization", "")
    token = header.partition(" ")[2].strip() or websocket.query_params.get("token", "")
    try:
        who = (
            await run_in_threadpool(ctx.check_token, client_of(websocket), token) if token else None
        )
    except HTTPException:
        await websocket.close(code=4429, reason="too many unknown tokens")
        return
    if who is None or who.kind == "worker":
        await websocket.close(code=4401, reason="missing or unknown token")
        return
    try:
        hello = await check(ctx, who)
    except (HTTPException, queue.NotFoundError):
        await websocket.close(code=4404, reason="not found")
        return
    key, counts = auth.digest(token), ctx.sockets_per_token
    if counts.get(key, 0) >= settings.max_sockets_per_token:
        await websocket.close(code=4429, reason="too many live connections for this token")
        return
    counts[key] = counts.get(key, 0) + 1
    subscriber = ctx.hub.subscribe(topics)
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
        ctx.hub.unsubscribe(subscriber)
        counts[key] -= 1
        if not counts[key]:
            del counts[key]
        with contextlib.suppress(RuntimeError):
            await websocket.close()


@router.websocket("/api/runs/{run_id}/live")
async def run_live(websocket: WebSocket, run_id: RunId) -> None:
    async def check(ctx: AppContext, who: Principal) -> dict[str, Any]:
        run = await run_in_threadpool(ctx.load_run, who, run_id)
        return {"run": RunOut.of(run).model_dump(mode="json")}

    await _live(websocket, {f"run:{run_id}"}, check)


@router.websocket("/api/experiments/{experiment_id}/live")
async def experiment_live(websocket: WebSocket, experiment_id: ExperimentId) -> None:
    async def check(ctx: AppContext, who: Principal) -> dict[str, Any]:
        experiment = await run_in_threadpool(load_experiment, ctx, experiment_id, who)
        return {"experiment": experiment.model_dump(mode="json")}

    await _live(websocket, {f"experiment:{experiment_id}"}, check)
