"""A real backend process (no local worker: the tests report as the worker), the real viewer
command, and fake episodes."""

import math
import os
import random
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.support import start_backend, stop_group

ADMIN_TOKEN = "viewer-admin-token-for-tests-" + "a" * 24
WORKER_TOKEN = "viewer-worker-token-for-tests-" + "w" * 24
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
WORKER = {"Authorization": f"Bearer {WORKER_TOKEN}"}
ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Backend:
    url: str

    def create_run(
        self, algo: str = "maddpg", scenario: str = "3a2o", **config: Any
    ) -> dict[str, Any]:
        body = {"algo": algo, "scenario": scenario, "config": {"episodes": 30, **config}}
        response = httpx.post(f"{self.url}/api/runs", json=body, headers=ADMIN)
        assert response.status_code == 201, response.text
        run: dict[str, Any] = response.json()
        return run

    def claim(self, run_id: int) -> int:
        """Claim the queued run as a worker; its attempt number."""
        response = httpx.post(
            f"{self.url}/api/worker/claim", json={"worker_id": "viewer-test"}, headers=WORKER
        )
        assert response.status_code == 200, response.text
        claimed = response.json()["run"]
        assert claimed is not None
        assert claimed["id"] == run_id, claimed
        attempt: int = claimed["attempt"]
        return attempt

    def report(
        self,
        run_id: int,
        attempt: int,
        steps: range = range(0),
        frames: dict[int, list[dict[str, Any]]] | None = None,
    ) -> None:
        points = [
            {"step": s, "values": {"reward": -5.0 + 0.5 * s, "tec": float(s % 3)}} for s in steps
        ]
        body = {
            "attempt": attempt,
            "points": points,
            "frames": [{"episode": e, "frames": f} for e, f in (frames or {}).items()],
        }
        response = httpx.post(
            f"{self.url}/api/worker/runs/{run_id}/report", json=body, headers=WORKER, timeout=30
        )
        assert response.status_code == 200, response.text


@contextmanager
def running_backend(directory: Path) -> Iterator[Backend]:
    """``python -m backend --workers 0`` on a free loopback port, SQLite under directory."""
    env = {
        key: value
        for key, value in os.environ.items()
        if not key.startswith("SWARMDECK_") and key != "DATABASE_URL"
    }
    env.update(
        SWARMDECK_ADMIN_TOKEN=ADMIN_TOKEN, SWARMDECK_WORKER_TOKEN=WORKER_TOKEN, OMP_NUM_THREADS="1"
    )
    process, url = start_backend(directory / "data", directory / "backend.log", env)
    try:
        yield Backend(url)
    finally:
        stop_group(process, 20)


@pytest.fixture
def backend(tmp_path: Path) -> Iterator[Backend]:
    with running_backend(tmp_path) as started:
        yield started


@contextmanager
def running_viewer(backend: Backend, run_id: int, *extra: str) -> Iterator[str]:
    """``python -m backend.viewer`` (the token from SWARMDECK_TOKEN) on a free port; yields
    the URL it prints."""
    env = {**os.environ, "SWARMDECK_TOKEN": ADMIN_TOKEN}
    process = subprocess.Popen(
        [
            *(sys.executable, "-m", "backend.viewer", "--run", str(run_id)),
            *("--api", backend.url, "--port", "0", *extra),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    assert process.stdout is not None
    output, url = [], None
    deadline = time.monotonic() + 60
    try:
        while url is None and time.monotonic() < deadline and process.poll() is None:
            ready, _, _ = select.select([process.stdout], [], [], 0.5)
            if not ready:
                continue
            line = process.stdout.readline()
            output.append(line)
            if "swarmdeck view: run" in line and " at http://" in line:
                url = line.split(" at ", 1)[1].split()[0]
        if url is None:
            raise RuntimeError("viewer did not start:\n" + "".join(output))
        yield url
    finally:
        stop_group(process, 20)


def fake_episode(
    n_uavs: int = 3, n_targets: int = 3, n_threats: int = 2, steps: int = 40, seed: int = 0
) -> list[dict[str, Any]]:
    """Frames shaped like ``UAVSwarmEnv.snapshot``: UAVs fly straight at their targets,
    which drift; a target is captured once a UAV is close. Deterministic per seed."""
    rng = random.Random(seed)

    def point() -> list[float]:
        return [rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8)]

    uavs = [point() for _ in range(n_uavs)]
    targets = [point() for _ in range(n_targets)]
    threats = [point() for _ in range(n_threats)]
    alive = [True] * n_targets
    assignment = [i % n_targets for i in range(n_uavs)]
    headings = [0.0] * n_uavs
    frames = []
    for t in range(steps):
        frames.append(
            {
                "t": t,
                "uav_pos": [list(p) for p in uavs],
                "uav_heading": list(headings),
                "target_pos": [list(p) for p in targets],
                "fuzzy_target_pos": [[x + 0.01, y - 0.01] for x, y in targets],
                "target_alive": list(alive),
                "threat_pos": [list(p) for p in threats],
                "assignment": list(assignment),
            }
        )
        for i, (x, y) in enumerate(uavs):
            gx, gy = targets[assignment[i]]
            headings[i] = math.atan2(gy - y, gx - x)
            uavs[i] = [x + 0.02 * math.cos(headings[i]), y + 0.02 * math.sin(headings[i])]
            if math.dist(uavs[i], targets[assignment[i]]) < 0.12:
                alive[assignment[i]] = False
        for j in range(n_targets):
            if alive[j]:
                targets[j] = [targets[j][0] + 0.004, targets[j][1] - 0.003]
    return frames
