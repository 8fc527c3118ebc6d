"""Real processes for the Ray tests: a local Ray head, a backend and a Ray worker agent.

Everything binds to 127.0.0.1: Ray takes the loopback address as its node IP only with
RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 (its single-machine mode), and then binds its servers to it.
Every process is started in its own session and stopped by its own pid (never ``ray stop``,
which would stop every Ray on the machine). Ray's token authentication is on, with a token
made for the test.
"""

import contextlib
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import httpx

from tests.support import free_port

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent

ADMIN_TOKEN = "ray-test-admin-" + secrets.token_hex(16)
WORKER_TOKEN = "ray-test-worker-" + secrets.token_hex(16)
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}

#: Two short runs of the issue: 20 episodes of 2 envs x 20 steps, checkpoints every 10.
SHORT: dict[str, Any] = {
    "episodes": 20,
    "n_envs": 2,
    "max_steps": 20,
    "warmup_transitions": 40,
    "batch_size": 16,
    "buffer_size": 5000,
    "checkpoint_every": 10,
}

#: The same without an end, for the runs a test cancels or kills.
LONG: dict[str, Any] = {**SHORT, "episodes": 1_000_000}


def tail(path: Path, lines: int = 60) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def wait_until(condition: Callable[[], object], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        time.sleep(0.2)


def cmdline(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return [part.decode(errors="replace") for part in raw.split(b"\0") if part]


def runner_pids(folder: Path) -> list[int]:
    """Live ``workers.runner`` processes training from a spec under ``folder``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            args = cmdline(int(entry.name))
            if "workers.runner" in args and any(a.startswith(str(folder)) for a in args):
                found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except OSError:
        return False
    return state != "Z"


def stop_process(
    process: subprocess.Popen[bytes], grace_s: float, dump_stacks: bool = False
) -> None:
    """SIGTERM the process, then SIGKILL its whole session after ``grace_s``; with
    ``dump_stacks``, a process still running then is first sent SIGUSR1 (a worker writes its
    threads' stacks to its log on it), so that the log shows where it hung."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(grace_s)
        if dump_stacks and process.poll() is None:
            process.send_signal(signal.SIGUSR1)
            time.sleep(2)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait(10)


class Process:
    """A started process with its log file."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        self.stream: IO[bytes] = log.open("wb")
        self.process = subprocess.Popen(
            args,
            env=env,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=self.stream,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.process.pid

    def stop(self, grace_s: float = 30.0, dump_stacks: bool = False) -> None:
        stop_process(self.process, grace_s, dump_stacks)
        self.stream.close()


def base_env() -> dict[str, str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("RAY_", "SWARMDECK_")) and k != "DATABASE_URL"
    }
    env.update({"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})
    return env


class RayHead:
    """``ray start --head --block`` with 2 CPUs on 127.0.0.1, token authentication on."""

    def __init__(self, num_cpus: int = 2) -> None:
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        # Ray's socket paths must stay short: a temp dir of its own right under /tmp.
        self.temp_dir = Path(tempfile.mkdtemp(prefix="sdray-", dir="/tmp"))
        self.env = {
            **base_env(),
            "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
            "RAY_AUTH_MODE": "token",
            "RAY_AUTH_TOKEN": secrets.token_hex(32),
            "RAY_USAGE_STATS_ENABLED": "0",
        }
        self.head = Process(
            [
                str(BIN / "ray"),
                "start",
                "--head",
                "--block",
                f"--port={self.port}",
                f"--num-cpus={num_cpus}",
                "--num-gpus=0",
                "--include-dashboard=false",
                "--disable-usage-stats",
                "--object-store-memory=100000000",
                f"--temp-dir={self.temp_dir}",
            ],
            self.env,
            self.temp_dir / "head.log",
        )
        try:
            wait_until(self._started, 120, "the Ray head to start")
        except AssertionError:
            self.stop()
            raise AssertionError("Ray did not start:\n" + tail(self.head.log)) from None

    def _started(self) -> bool:
        if self.head.process.poll() is not None:
            raise AssertionError("ray start exited:\n" + tail(self.head.log))
        return "Ray runtime started" in self.head.log.read_text(errors="replace")

    def stop(self) -> None:
        self.head.stop(grace_s=15.0)
        shutil.rmtree(self.temp_dir, ignore_errors=True)


class Backend:
    """``python -m backend --workers 0`` on SQLite, with a short lease."""

    def __init__(self, folder: Path, lease_s: float = 10.0) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **base_env(),
            "SWARMDECK_ADMIN_TOKEN": ADMIN_TOKEN,
            "SWARMDECK_WORKER_TOKEN": WORKER_TOKEN,
            "SWARMDECK_LEASE_S": str(lease_s),
        }
        folder.mkdir(parents=True, exist_ok=True)
        self.server = Process(
            [
                sys.executable,
                "-m",
                "backend",
                "--port",
                str(self.port),
                "--data-dir",
                str(folder / "data"),
                "--workers",
                "0",
            ],
            env,
            folder / "backend.log",
        )
        wait_until(self._healthy, 60, "the backend to answer /api/health")

    def _healthy(self) -> bool:
        if self.server.process.poll() is not None:
            raise AssertionError("the backend exited:\n" + tail(self.server.log))
        try:
            return httpx.get(f"{self.url}/api/health", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False

    def launch(self, config: dict[str, Any], algo: str = "maddpg") -> int:
        answer = httpx.post(
            f"{self.url}/api/runs", headers=ADMIN, json={"algo": algo, "config": config}
        )
        assert answer.status_code == 201, answer.text
        run_id: int = answer.json()["id"]
        return run_id

    def run(self, run_id: int) -> dict[str, Any]:
        body: dict[str, Any] = httpx.get(f"{self.url}/api/runs/{run_id}", headers=ADMIN).json()
        return body

    def cancel(self, run_id: int) -> dict[str, Any]:
        body: dict[str, Any] = httpx.post(
            f"{self.url}/api/runs/{run_id}/cancel", headers=ADMIN
        ).json()
        return body

    def wait_for(
        self,
        run_id: int,
        condition: Callable[[dict[str, Any]], bool],
        what: str,
        timeout: float = 120,
    ) -> dict[str, Any]:
        found: list[dict[str, Any]] = []

        def check() -> bool:
            found[:] = [self.run(run_id)]
            return condition(found[0])

        try:
            wait_until(check, timeout, f"run {run_id}: {what}")
        except AssertionError as err:
            raise AssertionError(f"{err}; the run: {json.dumps(found[-1])[:2000]}") from None
        return found[0]

    def stop(self) -> None:
        self.server.stop()


class RayAgent:
    """``python -m workers --ray ADDRESS`` against the backend."""

    def __init__(self, head: RayHead, backend: Backend, folder: Path, slots: int = 2) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.data_dir = folder / "worker"
        self.agent = Process(
            [
                sys.executable,
                "-m",
                "workers",
                "--api",
                backend.url,
                "--token",
                WORKER_TOKEN,
                "--ray",
                head.address,
                "--slots",
                str(slots),
                "--data",
                str(self.data_dir),
                "--grace",
                "3",
                "--connect-timeout",
                "30",
            ],
            {k: v for k, v in head.env.items() if k != "RAY_USAGE_STATS_ENABLED"},
            folder / "agent.log",
        )
        wait_until(self._connected, 60, "the agent to connect to Ray")

    def _connected(self) -> bool:
        if self.agent.process.poll() is not None:
            raise AssertionError("the agent exited:\n" + tail(self.agent.log))
        return "on the Ray cluster at" in self.log()

    def log(self) -> str:
        return self.agent.log.read_text(errors="replace")

    def attempt_dir(self, run_id: int, attempt: int) -> Path:
        return self.data_dir / "runs" / str(run_id) / f"attempt-{attempt}"

    def task_info(self, run_id: int, attempt: int) -> dict[str, Any] | None:
        """The attempt's ray-task.json (node and pid of its Ray worker), once written."""
        try:
            info: dict[str, Any] = json.loads(
                (self.attempt_dir(run_id, attempt) / "ray-task.json").read_text()
            )
        except (OSError, ValueError):
            return None
        return info

    def stop(self, grace_s: float = 30.0) -> int | None:
        """SIGTERM, SIGKILL after ``grace_s``; the exit code (negative: killed by a signal).
        An agent that has not exited by then writes its threads' stacks to its log first."""
        self.agent.stop(grace_s, dump_stacks=True)
        return self.agent.process.returncode
