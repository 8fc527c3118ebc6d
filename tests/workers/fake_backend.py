"""A small backend that speaks the worker contract, for the worker's tests.

It keeps everything in memory and records what the worker sent, so a test can check that every
point arrived exactly once and that no checkpoint overtook its points. Switches on ``FakeBackend``
make it answer 503 to reports, 409 to heartbeats, or ask for a cancel.
"""

import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Annotated, Any

import uvicorn
from fastapi import Depends, FastAPI, Header, HTTPException, Request, Response

TOKEN = "worker-secret"


@dataclass
class FakeRun:
    id: int
    config: dict[str, Any]
    lease_s: float = 5.0
    algo: str = "maddpg"
    scenario: str = "3a2o"
    seed: int = 0
    attempt: int = 0
    status: str = "queued"
    checkpoint: bytes | None = None
    checkpoint_episode: int | None = None


@dataclass
class FakeBackend:
    runs: dict[int, FakeRun] = field(default_factory=dict)
    queue: list[int] = field(default_factory=list)
    points: dict[tuple[int, str, int], float | None] = field(default_factory=dict)
    deliveries: Counter[tuple[int, int]] = field(default_factory=Counter)
    trajectories: list[tuple[int, int, int]] = field(default_factory=list)
    uploads: list[tuple[int, int, int, int]] = field(default_factory=list)
    """(run, episode, bytes, steps delivered by then)"""
    finishes: dict[int, dict[str, Any]] = field(default_factory=dict)
    heartbeats: Counter[int] = field(default_factory=Counter)
    fail_reports: int = 0
    """The next this many reports are answered 503 (and not stored)."""
    refused_reports: int = 0
    heartbeat_conflict: bool = False
    cancel: bool = False
    conflict_answered_at: float | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def enqueue(self, run: FakeRun) -> FakeRun:
        with self.lock:
            self.runs[run.id] = run
            self.queue.append(run.id)
        return run

    def steps(self, run_id: int) -> list[int]:
        with self.lock:
            return sorted(step for (run, step) in self.deliveries if run == run_id)


def make_app(backend: FakeBackend) -> FastAPI:
    app = FastAPI()

    def authorized(authorization: Annotated[str, Header()] = "") -> None:
        if authorization != f"Bearer {TOKEN}":
            raise HTTPException(401, "bad worker token")

    def running(run_id: int, attempt: int) -> FakeRun:
        run = backend.runs.get(run_id)
        if run is None or run.status != "running" or run.attempt != attempt:
            raise HTTPException(409, "stale attempt")
        return run

    auth = [Depends(authorized)]

    @app.post("/api/worker/claim", dependencies=auth)
    def claim(body: dict[str, Any]) -> dict[str, Any]:
        with backend.lock:
            if not backend.queue:
                return {"run": None}
            run = backend.runs[backend.queue.pop(0)]
            run.status, run.attempt = "running", run.attempt + 1
            return {
                "run": {
                    "id": run.id,
                    "attempt": run.attempt,
                    "algo": run.algo,
                    "scenario": run.scenario,
                    "seed": run.seed,
                    "config": run.config,
                    "lease_s": run.lease_s,
                    "checkpoint_episode": run.checkpoint_episode,
                }
            }

    @app.post("/api/worker/runs/{run_id}/heartbeat", dependencies=auth)
    def heartbeat(run_id: int, body: dict[str, Any]) -> dict[str, Any]:
        with backend.lock:
            running(run_id, body["attempt"])
            backend.heartbeats[run_id] += 1
            if backend.heartbeat_conflict:
                backend.conflict_answered_at = time.monotonic()
                raise HTTPException(409, "the run was re-queued")
            return {"lease_expires_at": time.time() + 5.0, "cancel": backend.cancel}

    @app.post("/api/worker/runs/{run_id}/report", dependencies=auth)
    def report(run_id: int, body: dict[str, Any], response: Response) -> dict[str, Any]:
        with backend.lock:
            running(run_id, body["attempt"])
            if backend.fail_reports > 0:
                backend.fail_reports -= 1
                raise HTTPException(503, "database busy")
            for point in body["points"]:
                backend.deliveries[(run_id, point["step"])] += 1
                for series, value in point["values"].items():
                    backend.points[(run_id, series, point["step"])] = value
            for trajectory in body["frames"]:
                backend.trajectories.append(
                    (run_id, trajectory["episode"], len(trajectory["frames"]))
                )
            return {"stored": len(body["points"]), "cancel": backend.cancel}

    @app.put("/api/worker/runs/{run_id}/checkpoint", dependencies=auth, status_code=201)
    async def put_checkpoint(
        run_id: int, attempt: int, episode: int, request: Request
    ) -> dict[str, Any]:
        data = await request.body()
        with backend.lock:
            run = running(run_id, attempt)
            run.checkpoint, run.checkpoint_episode = data, episode
            delivered = sum(1 for (run, _) in backend.deliveries if run == run_id)
            backend.uploads.append((run_id, episode, len(data), delivered))
        return {}

    @app.get("/api/worker/runs/{run_id}/checkpoint", dependencies=auth)
    def get_checkpoint(run_id: int) -> Response:
        run = backend.runs.get(run_id)
        if run is None or run.checkpoint is None:
            raise HTTPException(404, "no checkpoint")
        return Response(run.checkpoint, media_type="application/octet-stream")

    @app.post("/api/worker/runs/{run_id}/finish", dependencies=auth)
    def finish(run_id: int, body: dict[str, Any]) -> dict[str, Any]:
        with backend.lock:
            run = running(run_id, body["attempt"])
            run.status = body["status"]
            backend.finishes[run_id] = body
            return {}

    return app


class ServerThread:
    """uvicorn serving an app on 127.0.0.1 (a free port) in a background thread."""

    def __init__(self, app: FastAPI, port: int = 0) -> None:
        self.socket = socket.socket()
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.socket.bind(("127.0.0.1", port))
        self.port = self.socket.getsockname()[1]
        config = uvicorn.Config(app, log_level="warning", lifespan="off")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.socket]}, daemon=True
        )

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        self.thread.start()
        deadline = time.monotonic() + 10
        while not self.server.started:
            assert time.monotonic() < deadline, "the fake backend did not start"
            time.sleep(0.01)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(10)
        self.socket.close()
