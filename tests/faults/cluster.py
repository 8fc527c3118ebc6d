"""Real processes for the fault tests: a backend, workers and their training subprocesses.

Each process is started on its own, the way an operator runs them, so that a test can
signal exactly one of them: ``python -m backend --workers 0`` (no local worker) and
``python -m workers`` per worker. A worker's training subprocess (``python -m
workers.runner``) is found as its child in /proc. Everything a test started is killed by
pid when the test ends, orphaned training processes included.
"""

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
from sqlalchemy import func, select
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from db import Database
from db.models import MetricPoint, Run, RunStatus
from tests.support import free_port, start_backend

ADMIN_TOKEN = "fault-admin-token-" + "a" * 30
WORKER_TOKEN = "fault-worker-token-" + "w" * 30
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
WORKER = {"Authorization": f"Bearer {WORKER_TOKEN}"}

#: A tiny run: 2 envs x 20 steps, a checkpoint every 10 episodes (about one a second here).
TINY: dict[str, Any] = {
    "n_envs": 2,
    "max_steps": 20,
    "warmup_transitions": 40,
    "batch_size": 16,
    "buffer_size": 5000,
    "checkpoint_every": 10,
}

#: Checkpoints further apart than the worker's reports (half a second, ~6 episodes here), so
#: that an attempt that dies has reported episodes past its last checkpoint.
SPARSE: dict[str, Any] = {**TINY, "checkpoint_every": 20}


def tail(path: Path, lines: int = 40) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8") as stat:
            state = stat.read().rpartition(")")[2].split()[0]
    except OSError:
        return False
    return state != "Z"


def children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (from /proc/*/stat)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rpartition(")")[2].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(entry.name))
    return found


def cmdline(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return [part.decode(errors="replace") for part in raw.split(b"\0") if part]


class Backend:
    """``python -m backend --workers 0`` on a fixed port; it can be killed and started again."""

    def __init__(self, folder: Path, database_url: str, env: dict[str, str]) -> None:
        self.folder = folder
        self.data_dir = folder / "data"
        self.database_url = database_url
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = folder / "backend.log"
        self.env = env
        self.process: subprocess.Popen[bytes] | None = None
        self.http = httpx.Client(base_url=self.url, headers=ADMIN, timeout=10)

    def start(self, timeout: float = 60) -> None:
        """Start it (again) on its port, in our process group: ``kill`` signals it alone."""
        env = {**self.env, "DATABASE_URL": self.database_url}
        self.process, _ = start_backend(
            self.data_dir, self.log_path, env, port=self.port, new_session=False, timeout=timeout
        )

    def kill(self) -> None:
        """SIGKILL, and wait until it is gone."""
        assert self.process is not None
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(10)

    # -- the API, as a user --------------------------------------------------------------------

    def create_run(self, config: dict[str, Any], algo: str = "maddpg", seed: int = 0) -> int:
        answer = self.http.post("/api/runs", json={"algo": algo, "seed": seed, "config": config})
        assert answer.status_code == 201, answer.text
        run_id: int = answer.json()["id"]
        return run_id

    def run(self, run_id: int) -> dict[str, Any]:
        answer = self.http.get(f"/api/runs/{run_id}")
        assert answer.status_code == 200, answer.text
        body: dict[str, Any] = answer.json()
        return body

    def metrics(self, run_id: int) -> dict[str, dict[str, list[Any]]]:
        """Every stored point, from /api/runs/{id}/metrics.json."""
        answer = self.http.get(f"/api/runs/{run_id}/metrics.json")
        assert answer.status_code == 200, answer.text
        series: dict[str, dict[str, list[Any]]] = answer.json()["series"]
        return series

    def wait_run(
        self,
        run_id: int,
        condition: Callable[[dict[str, Any]], bool],
        what: str,
        timeout: float = 60,
        logs: tuple[Path, ...] = (),
    ) -> dict[str, Any]:
        """Polls the run until ``condition(run)``; fails with the run and the logs if not."""
        deadline = time.monotonic() + timeout
        run: dict[str, Any] = {}
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.TransportError):
                run = self.run(run_id)
                if condition(run):
                    return run
            time.sleep(0.1)
        shown = {k: run.get(k) for k in ("status", "attempt", "episodes_done", "reason")}
        text = "\n".join(f"--- {p.name}\n{tail(p)}" for p in (self.log_path, *logs))
        raise AssertionError(
            f"run {run_id}: not {what} after {timeout} s: {shown}\n"
            f"events: {json.dumps(run.get('events'), indent=1)}\n{text}"
        )

    def close(self) -> None:
        self.http.close()
        if self.process is not None and self.process.poll() is None:
            self.kill()


class Worker:
    """``python -m workers`` with its own data folder; its training runs in child processes."""

    def __init__(self, folder: Path, name: str, api: str, env: dict[str, str], slots: int) -> None:
        self.name = name
        self.log_path = folder / f"worker-{name}.log"
        self.trainers_seen: set[int] = set()
        with self.log_path.open("ab") as log:
            self.process = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "workers",
                    "--api",
                    api,
                    "--token",
                    WORKER_TOKEN,
                    "--worker-id",
                    name,
                    "--data",
                    str(folder / f"worker-{name}"),
                    "--slots",
                    str(slots),
                    "--grace",
                    "2",
                ],
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
            )

    @property
    def pid(self) -> int:
        return self.process.pid

    def trainers(self) -> list[int]:
        """The pids of its live training subprocesses (``python -m workers.runner``)."""
        found = [p for p in children(self.pid) if "workers.runner" in cmdline(p)]
        self.trainers_seen.update(found)
        return found

    def trainer_of(self, run_id: int, attempt: int) -> int | None:
        """The training subprocess of one attempt (its spec path names the run and attempt)."""
        needle = f"/runs/{run_id}/attempt-{attempt}/"
        for pid in self.trainers():
            if any(needle in part for part in cmdline(pid)):
                return pid
        return None

    def signal(self, number: int) -> None:
        self.trainers()  # remember the children before they may become orphans
        self.process.send_signal(number)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def close(self) -> None:
        self.trainers()
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGCONT)  # a stopped process cannot die otherwise
            self.process.kill()
            self.process.wait(10)
        for pid in self.trainers_seen:
            if alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)


class LiveViewer:
    """A WebSocket client of one run's live stream, keeping every message in a thread."""

    def __init__(self, backend: Backend, run_id: int) -> None:
        address = backend.url.replace("http", "ws") + f"/api/runs/{run_id}/live"
        self.socket = connect(f"{address}?token={ADMIN_TOKEN}", open_timeout=10)
        hello = json.loads(self.socket.recv(timeout=10))
        assert hello["type"] == "hello", hello
        self.messages: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        with contextlib.suppress(ConnectionClosed, OSError):
            for raw in self.socket:
                batch = json.loads(raw)
                with self.lock:
                    self.messages.extend(batch["messages"])

    def received(self) -> list[dict[str, Any]]:
        with self.lock:
            return list(self.messages)

    def close(self) -> None:
        self.socket.close()
        self.thread.join(5)


class Cluster:
    """One test's backend and workers, on one database, in one folder."""

    def __init__(
        self,
        folder: Path,
        database_url: str,
        lease_s: float,
        max_attempts: int = 3,
        sweep_interval_s: float = 0.5,
    ) -> None:
        self.folder = folder
        self.database_url = database_url
        self.env = {
            **os.environ,
            "SWARMDECK_ADMIN_TOKEN": ADMIN_TOKEN,
            "SWARMDECK_WORKER_TOKEN": WORKER_TOKEN,
            "SWARMDECK_LEASE_S": str(lease_s),
            "SWARMDECK_SWEEP_INTERVAL_S": str(sweep_interval_s),
            "SWARMDECK_MAX_ATTEMPTS": str(max_attempts),
            "OMP_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1",
        }
        self.backend = Backend(folder, database_url, self.env)
        self.workers: list[Worker] = []
        self.viewers: list[LiveViewer] = []
        self._db: Database | None = None

    def start_worker(self, name: str, slots: int = 1) -> Worker:
        worker = Worker(self.folder, name, self.backend.url, self.env, slots)
        self.workers.append(worker)
        return worker

    def watch(self, run_id: int) -> LiveViewer:
        viewer = LiveViewer(self.backend, run_id)
        self.viewers.append(viewer)
        return viewer

    def logs(self) -> tuple[Path, ...]:
        return tuple(w.log_path for w in self.workers)

    def wait_run(
        self,
        run_id: int,
        condition: Callable[[dict[str, Any]], bool],
        what: str,
        timeout: float = 60,
    ) -> dict[str, Any]:
        return self.backend.wait_run(run_id, condition, what, timeout, self.logs())

    @property
    def db(self) -> Database:
        """The database itself, for what the API does not show."""
        if self._db is None:
            self._db = Database(self.database_url)
        return self._db

    def runs_in(self, status: RunStatus) -> list[int]:
        with self.db.read() as session:
            return list(session.scalars(select(Run.id).where(Run.status == status)))

    def stored_points(self, run_id: int) -> dict[str, tuple[int, int, int, int]]:
        """Per series: (rows, distinct steps, lowest step, highest step), in the database."""
        query = (
            select(
                MetricPoint.series,
                func.count(),
                func.count(MetricPoint.step.distinct()),
                func.min(MetricPoint.step),
                func.max(MetricPoint.step),
            )
            .where(MetricPoint.run_id == run_id)
            .group_by(MetricPoint.series)
        )
        with self.db.read() as session:
            return {row[0]: (row[1], row[2], row[3], row[4]) for row in session.execute(query)}

    def sqlite_integrity(self) -> list[str]:
        """``PRAGMA integrity_check`` of the SQLite file (["ok"] when sound)."""
        path = self.database_url.removeprefix("sqlite:///")
        connection = sqlite3.connect(path, timeout=10)
        try:
            return [row[0] for row in connection.execute("PRAGMA integrity_check")]
        finally:
            connection.close()

    def close(self) -> None:
        for viewer in self.viewers:
            viewer.close()
        for worker in self.workers:
            worker.close()
        self.backend.close()
        if self._db is not None:
            self._db.dispose()


def wait_until(condition: Callable[[], object], what: str, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting until {what}")
        time.sleep(0.05)


def assert_every_step_once(cluster: Cluster, run_id: int, episodes: int) -> None:
    """Every series holds each step 0..episodes-1 exactly once (API export and database)."""
    series = cluster.backend.metrics(run_id)
    assert series, "no series stored"
    for name, points in series.items():
        assert points["step"] == list(range(episodes)), name
    stored = cluster.stored_points(run_id)
    assert stored.keys() == series.keys()
    assert all(counts == (episodes, episodes, 0, episodes - 1) for counts in stored.values()), (
        stored
    )


def claims(run: dict[str, Any]) -> list[dict[str, Any]]:
    """The run's transitions into running (one per attempt), oldest first."""
    return [e for e in run["events"] if e["to_status"] == "running"]


def resumed_at(viewer: LiveViewer, attempt: int) -> tuple[int | None, int]:
    """(checkpoint episode at the claim of ``attempt``, first step that attempt pushed)."""
    messages = viewer.received()
    for i, message in enumerate(messages):
        if (
            message["type"] == "status"
            and message["run"]["status"] == "running"
            and message["run"]["attempt"] == attempt
        ):
            later = [m for m in messages[i + 1 :] if m["type"] == "points"]
            assert later, f"attempt {attempt} pushed no points"
            first: int = later[0]["points"][0]["step"]
            return message["run"]["checkpoint_episode"], first
    raise AssertionError(f"no claim of attempt {attempt} in {len(messages)} live messages")


#: Series that measure time: they differ between two attempts at the same step.
TIMED = frozenset({"wall_s", "transitions_per_s"})


def pushed_by(messages: list[dict[str, Any]], attempt: int) -> dict[int, dict[str, Any]]:
    """Values per step of the points pushed live from the claim of ``attempt`` until the next
    claim."""
    pushed: dict[int, dict[str, Any]] = {}
    inside = False
    for message in messages:
        if message["type"] == "status" and message["run"]["status"] == "running":
            inside = message["run"]["attempt"] == attempt
        elif inside and message["type"] == "points":
            for point in message["points"]:
                pushed[point["step"]] = point["values"]
    return pushed


def assert_resume_was_exact(
    cluster: Cluster, run_id: int, first_attempt: dict[int, dict[str, Any]], checkpoint: int
) -> None:
    """The steps the dead attempt had reported past the checkpoint were deleted and trained
    again by the next attempt from the checkpoint: with the same values (time aside)."""
    redone = sorted(s for s in first_attempt if s >= checkpoint)
    if not redone:  # the attempt was stopped right after a checkpoint: nothing to compare
        return
    stored = {
        name: dict(zip(series["step"], series["value"], strict=True))
        for name, series in cluster.backend.metrics(run_id).items()
        if name not in TIMED
    }
    for name, values in stored.items():
        assert {s: values[s] for s in redone} == {s: first_attempt[s][name] for s in redone}, name
