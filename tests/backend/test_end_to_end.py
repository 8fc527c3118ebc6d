"""A real backend process with a real local worker: launch, watch live, cancel, share."""

import asyncio
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import websockets

from tests.backend.conftest import USER_TOKEN, WORKER_TOKEN
from tests.support import run_coroutine, start_backend, stop_group

USER = {"Authorization": f"Bearer {USER_TOKEN}"}
SMALL = {
    "n_envs": 2,
    "max_steps": 20,
    "warmup_transitions": 40,
    "batch_size": 16,
    "buffer_size": 5000,
    "checkpoint_every": 10,
}


@pytest.fixture
def server(database_url: str, tmp_path: Path) -> Iterator[str]:
    """``swarmdeck serve`` with one local worker, on SQLite or PostgreSQL."""
    env = {
        **os.environ,
        "SWARMDECK_ADMIN_TOKEN": USER_TOKEN,
        "SWARMDECK_WORKER_TOKEN": WORKER_TOKEN,
        "DATABASE_URL": database_url,
        "SWARMDECK_LEASE_S": "10",
        "OMP_NUM_THREADS": "1",
    }
    process, url = start_backend(tmp_path / "data", tmp_path / "server.log", env, workers=1)
    try:
        yield url
    finally:
        stop_group(process)


def wait_for(url: str, run_id: int, statuses: set[str], timeout: float = 120) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        run: dict[str, Any] = httpx.get(f"{url}/api/runs/{run_id}", headers=USER).json()
        if run["status"] in statuses:
            return run
        time.sleep(0.3)
    raise AssertionError(f"run {run_id} still {run['status']} after {timeout} s: {run['reason']}")


async def collect_live(url: str, experiment_id: int, until: float) -> list[dict[str, Any]]:
    """Every message the experiment's live stream pushes until the deadline."""
    messages: list[dict[str, Any]] = []
    address = (
        url.replace("http", "ws") + f"/api/experiments/{experiment_id}/live?token={USER_TOKEN}"
    )
    async with websockets.connect(address) as stream:
        hello = json.loads(await stream.recv())
        assert hello["type"] == "hello"
        while time.monotonic() < until:
            try:
                raw = await asyncio.wait_for(stream.recv(), timeout=until - time.monotonic())
            except TimeoutError:
                break
            messages += json.loads(raw)["messages"]
            done = {
                m["run"]["id"]
                for m in messages
                if m["type"] == "status" and m["run"]["status"] == "succeeded"
            }
            if len(done) == 2:
                break
    return messages


def test_launch_watch_live_and_succeed(server: str) -> None:
    body = {
        "name": "e2e",
        "algos": ["maddpg", "cmd-maddpg"],
        "seeds": [0],
        "config": {**SMALL, "episodes": 30},
    }
    experiment = httpx.post(f"{server}/api/experiments", json=body, headers=USER).json()
    messages = run_coroutine(collect_live(server, experiment["id"], time.monotonic() + 180))
    steps: dict[int, list[int]] = {}
    for message in messages:
        if message["type"] == "points":
            steps.setdefault(message["run_id"], []).extend(p["step"] for p in message["points"])
    assert set(steps) == {r["id"] for r in experiment["runs"]}
    for run in experiment["runs"]:
        final = wait_for(server, run["id"], {"succeeded", "failed"})
        assert final["status"] == "succeeded", final["reason"]
        assert sorted(steps[run["id"]]) == list(range(30))  # each step pushed once
        series = httpx.get(f"{server}/api/runs/{run['id']}/metrics.json", headers=USER).json()
        assert series["series"]["reward"]["step"] == list(range(30))
        assert final["checkpoint_episode"] == 30
    assert any(m["type"] == "frames" for m in messages)


def test_cancel_a_running_run_and_the_worker_lives_on(server: str) -> None:
    long = httpx.post(
        f"{server}/api/runs",
        headers=USER,
        json={"algo": "maddpg", "config": {**SMALL, "episodes": 100_000}},
    ).json()
    deadline = time.monotonic() + 60
    while httpx.get(f"{server}/api/runs/{long['id']}", headers=USER).json()["episodes_done"] < 3:
        assert time.monotonic() < deadline, "no progress"
        time.sleep(0.3)
    cancelled = httpx.post(f"{server}/api/runs/{long['id']}/cancel", headers=USER).json()
    assert cancelled["status"] == "cancelled"
    short = httpx.post(
        f"{server}/api/runs",
        headers=USER,
        json={"algo": "maddpg", "config": {**SMALL, "episodes": 5}},
    ).json()
    assert wait_for(server, short["id"], {"succeeded", "failed"})["status"] == "succeeded"
    final = httpx.get(f"{server}/api/runs/{long['id']}", headers=USER).json()
    assert final["status"] == "cancelled"
    assert final["episodes_done"] < 100_000


def test_share_link_reads_and_cannot_write(server: str) -> None:
    body = {"name": "shared", "algos": ["maddpg"], "seeds": [0], "config": {**SMALL, "episodes": 3}}
    experiment = httpx.post(f"{server}/api/experiments", json=body, headers=USER).json()
    link = httpx.post(f"{server}/api/experiments/{experiment['id']}/share", headers=USER).json()
    share = {"Authorization": f"Bearer {link['token']}"}
    assert (
        httpx.get(f"{server}/api/experiments/{experiment['id']}", headers=share).status_code == 200
    )
    refused = httpx.post(f"{server}/api/runs/{experiment['runs'][0]['id']}/cancel", headers=share)
    assert refused.status_code == 403
    launch = httpx.post(f"{server}/api/runs", headers=share, json={"algo": "maddpg"})
    assert launch.status_code == 403
    page = httpx.get(link["url"])
    assert page.status_code in (200, 503)  # the dashboard, or the note that it is not built
