"""The worker agent: claims queued runs while it has a free slot, one supervisor per run.

The claim loop asks the backend for a run whenever a slot is free, backing off (up to
``idle_max_s``) while nothing is queued or the backend is unreachable, and keeps trying through
backend restarts. Each claimed run gets a handle that sees it through to its finish:

- ``Agent`` (the default): a ``RunSupervisor`` (workers.supervisor) that trains it in its own
  process on this machine;
- ``RayAgent`` (workers.ray_executor): a Ray task on a cluster node, watched from here.

``stop()`` ends the loop: every run stops its training, delivers what it can for a while, and
finishes failed-retryable so the backend re-queues it.
"""

import logging
import os
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Generic, Protocol, TypeVar

from workers.api import ApiError, Backoff, ClaimedRun, TokenRefusedError, WorkerApi
from workers.executor import Executor, LocalExecutor
from workers.supervisor import RunOptions, RunSupervisor

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AgentOptions:
    """What the command line configures."""

    slots: int = 1
    """Runs trained at the same time."""
    data_dir: Path = Path("data/worker")
    """Run folders: ``data_dir/runs/<run id>/attempt-<n>`` (spec, config, stderr.log)."""
    idle_first_s: float = 0.5
    """First wait after an empty claim; it doubles while the queue stays empty."""
    idle_max_s: float = 5.0
    """Longest wait between two claims."""
    run: RunOptions = field(default_factory=RunOptions)


def default_worker_id() -> str:
    """host-pid: unique per agent process, readable in the backend's run history."""
    return f"{socket.gethostname()}-{os.getpid()}"


class RunHandle(Protocol):
    """What the claim loop needs of the thing that sees one claimed run through."""

    run: ClaimedRun

    def start(self) -> None:
        """Starts supervising in its own thread; ``on_exit`` is called once it has ended."""

    def join(self, timeout: float | None = None) -> None:
        """Waits for the end of supervision, at most ``timeout`` seconds."""

    def request_shutdown(self) -> None:
        """The worker is stopping: end training, deliver for a while, finish retryable."""

    def kill_now(self) -> None:
        """The worker must stop now: stop training at once and stop delivering."""


H = TypeVar("H", bound=RunHandle)


class ClaimLoop(Generic[H]):
    """Claims runs while a slot is free and gives each to ``supervise`` until ``stop()``."""

    def __init__(self, api: WorkerApi, options: AgentOptions) -> None:
        if options.slots < 1:
            raise ValueError(f"slots: expected integer >= 1, got {options.slots}")
        self.api = api
        self.options = options
        self.supervisors: dict[tuple[int, int], H] = {}
        """By (run id, attempt)."""
        self.lock = threading.Lock()
        self.wake = threading.Event()
        self.stopping = threading.Event()
        self.killed_at: float | None = None

    def supervise(self, run: ClaimedRun) -> H:
        """A new, not yet started handle for ``run`` that calls ``self._ended`` at its end."""
        raise NotImplementedError

    def active(self) -> list[H]:
        """The supervisors of the runs in progress."""
        with self.lock:
            return list(self.supervisors.values())

    def run(self, first: ClaimedRun | None = None) -> int:
        """The claim loop; returns 0 once stopped and every run has been wound up."""
        self.options.data_dir.mkdir(parents=True, exist_ok=True)
        if first is not None:
            self._start(first)
        idle = Backoff(self.options.idle_first_s, self.options.idle_max_s)
        while not self.stopping.is_set():
            if len(self.active()) >= self.options.slots:
                self._wait(1.0)
                continue
            try:
                claimed = self.api.claim()
            except TokenRefusedError as err:
                log.error("the backend refused the worker token: %s", err)
                self._wait(self.options.idle_max_s)
                continue
            except ApiError as err:
                delay = idle.next()
                log.warning("claim failed, retrying in %.1fs: %s", delay, err)
                self._wait(delay)
                continue
            if claimed is None:
                self._wait(idle.next())
                continue
            idle.reset()
            self._start(claimed)
        self._wind_up()
        return 0

    def stop(self) -> None:
        """Stops claiming and asks every run to stop (SIGTERM, then deliver and finish)."""
        self.stopping.set()
        for supervisor in self.active():
            supervisor.request_shutdown()
        self.wake.set()

    def kill(self) -> None:
        """Stops at once: SIGKILL every training process, wait at most 2 s for the rest."""
        self.killed_at = time.monotonic()
        self.stopping.set()
        for supervisor in self.active():
            supervisor.kill_now()
        self.wake.set()

    def _start(self, run: ClaimedRun) -> None:
        log.info(
            "claimed run %d attempt %d: %s on %s, seed %d",
            run.id,
            run.attempt,
            run.algo,
            run.scenario,
            run.seed,
        )
        supervisor = self.supervise(run)
        with self.lock:
            self.supervisors[(run.id, run.attempt)] = supervisor
        if self.stopping.is_set():
            supervisor.request_shutdown()
        supervisor.start()

    def _ended(self, supervisor: H) -> None:
        with self.lock:
            self.supervisors.pop((supervisor.run.id, supervisor.run.attempt), None)
        self.wake.set()

    def _wait(self, seconds: float) -> None:
        self.wake.wait(seconds)
        self.wake.clear()

    def _wind_up(self) -> None:
        for supervisor in self.active():
            supervisor.request_shutdown()
        while supervisors := self.active():
            supervisors[0].join(0.5)
            if self.killed_at is not None and time.monotonic() - self.killed_at > 2.0:
                log.warning("leaving %d run(s) to the backend's lease sweeper", len(supervisors))
                return


class Agent(ClaimLoop[RunSupervisor]):
    """Claims runs and trains each in a local subprocess (``executor``) until ``stop()``."""

    def __init__(
        self, api: WorkerApi, options: AgentOptions, executor: Executor | None = None
    ) -> None:
        super().__init__(api, options)
        self.executor = executor or LocalExecutor()

    def supervise(self, run: ClaimedRun) -> RunSupervisor:
        return RunSupervisor(
            self.api, self.executor, run, self.options.data_dir, self.options.run, self._ended
        )
