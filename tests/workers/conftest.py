"""Fixtures of the worker's tests: a fake backend on a free port and an agent in a thread."""

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.workers.fake_backend import TOKEN, FakeBackend, ServerThread, make_app
from workers.agent import Agent, AgentOptions
from workers.api import WorkerApi
from workers.supervisor import RunOptions

#: A training run of two batches of 4 envs x 10 steps: ~0.1 s of training after the imports.
TINY: dict[str, Any] = {
    "episodes": 8,
    "n_envs": 4,
    "max_steps": 10,
    "warmup_transitions": 16,
    "batch_size": 16,
    "buffer_size": 1000,
    "hidden": 16,
    "checkpoint_every": 4,
}

#: The same, without an end: for tests that kill, cancel or stop a run while it trains.
ENDLESS: dict[str, Any] = {**TINY, "episodes": 10_000_000, "checkpoint_every": 1_000_000}


@pytest.fixture(autouse=True)
def one_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """Training subprocesses inherit this: one thread each (the machine is shared)."""
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.setenv("MKL_NUM_THREADS", "1")


def wait_until(condition: Callable[[], object], timeout: float = 30.0, what: str = "") -> None:
    """Polls ``condition`` until it is true; fails the test after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout}s waiting for {what or condition}")
        time.sleep(0.02)


@pytest.fixture
def backend() -> Iterator[tuple[FakeBackend, str]]:
    """The fake backend's state and its base URL."""
    state = FakeBackend()
    server = ServerThread(make_app(state))
    server.start()
    yield state, server.url
    server.stop()


class RunningAgent:
    """An agent whose claim loop runs in a thread."""

    def __init__(self, agent: Agent) -> None:
        self.agent = agent
        self.code: int | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        self.code = self.agent.run()

    def stop(self) -> None:
        self.agent.stop()
        self.thread.join(30)
        assert not self.thread.is_alive(), "the agent did not stop"

    def close(self) -> None:
        self.agent.kill()
        self.thread.join(30)
        self.agent.api.close()


def make_agent(url: str, data_dir: Path, **run_options: Any) -> RunningAgent:
    """An agent on ``url`` with quick backoffs (keyword arguments override RunOptions)."""
    api = WorkerApi(url, TOKEN, "test-worker")
    options = AgentOptions(
        slots=1,
        data_dir=data_dir,
        idle_first_s=0.05,
        idle_max_s=0.2,
        run=RunOptions(
            **{"grace_s": 3.0, "max_age_s": 0.1, "retry_cap_s": 0.3, "torch_threads": 1}
            | run_options
        ),
    )
    return RunningAgent(Agent(api, options))


@pytest.fixture
def start_agent(
    backend: tuple[FakeBackend, str], tmp_path: Path
) -> Iterator[Callable[..., RunningAgent]]:
    """Starts an agent on the fake backend (keyword arguments override RunOptions)."""
    started: list[RunningAgent] = []

    def start(**run_options: Any) -> RunningAgent:
        running = make_agent(backend[1], tmp_path / "worker", **run_options)
        running.thread.start()
        started.append(running)
        return running

    yield start
    for running in started:
        running.close()
