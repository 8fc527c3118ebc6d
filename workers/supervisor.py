"""One claimed run, from claim to finish: the training process, its events, heartbeats, outbox.

A ``RunSupervisor`` owns three threads: its own (start the process, deliver the outbox in
order, decide the outcome, finish), a reader of the process's events (into the outbox) and a
heartbeat every ``lease_s / 3``. What the backend says steers it:

- 409 on any call: the attempt is stale (the run was cancelled or re-queued). The process is
  killed at once, everything not yet delivered is dropped, and finish is not called.
- ``cancel: true`` (heartbeat or report): SIGTERM, SIGKILL after ``grace_s``; what was produced
  until then is delivered, then finish(failed, "cancelled ...", retryable=False).
- network errors and 5xx: the same item is retried with capped backoff, in order, forever (a
  backend restart only delays delivery).
- worker shutdown: SIGTERM the process, deliver for at most ``shutdown_flush_s``, then
  finish(failed, "worker ... shut down ...", retryable=True) so the backend can re-queue at once;
  if the backend is unreachable by then, its lease sweeper recovers the run.
"""

import logging
import shutil
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

from workers.api import (
    ApiError,
    Backoff,
    ClaimedRun,
    RequestRejectedError,
    StaleAttemptError,
    WorkerApi,
)
from workers.events import (
    CheckpointEvent,
    EpisodeEvent,
    ErrorEvent,
    SummaryEvent,
    TrajectoryEvent,
    dumps,
    parse_event,
)
from workers.executor import Executor, RunProcess
from workers.outbox import CheckpointUpload, Outbox, Report
from workers.runner import CHECKPOINT, OUTGOING

log = logging.getLogger(__name__)

T = TypeVar("T")


@dataclass(frozen=True)
class RunOptions:
    """How a worker runs each run (the agent's command line sets these)."""

    grace_s: float = 10.0
    """Seconds between SIGTERM and SIGKILL when a run is cancelled or the worker stops."""
    shutdown_flush_s: float = 10.0
    """Seconds a stopping worker keeps delivering a run's pending data before it gives up."""
    max_points: int = 500
    """Points per report, at most."""
    max_age_s: float = 0.5
    """Seconds a report waits for more points before it is sent."""
    retry_cap_s: float = 5.0
    """Longest wait between two tries of the same request."""
    torch_threads: int | None = None
    """torch.set_num_threads in each training process (None: torch's default)."""


class Delivery(Enum):
    """How a retried call ended."""

    DONE = "done"
    STALE = "stale"
    GAVE_UP = "gave up"


@dataclass(frozen=True)
class Outcome:
    """What finish tells the backend."""

    status: str
    reason: str
    retryable: bool
    summary: dict[str, Any] = field(default_factory=dict)


def signal_name(number: int) -> str:
    """SIGKILL for 9, and so on."""
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class RunSupervisor:
    """Runs one claimed attempt of a run to its end (see the module's docstring)."""

    def __init__(
        self,
        api: WorkerApi,
        executor: Executor,
        run: ClaimedRun,
        data_dir: Path,
        options: RunOptions,
        on_exit: Callable[["RunSupervisor"], None] = lambda supervisor: None,
    ) -> None:
        self.api = api
        self.executor = executor
        self.run = run
        self.run_dir = (data_dir / "runs" / str(run.id) / f"attempt-{run.attempt}").resolve()
        self.options = options
        self.on_exit = on_exit
        self.outbox = Outbox(options.max_points, options.max_age_s)
        self.process: RunProcess | None = None
        self.stale = threading.Event()
        self.cancel = threading.Event()
        self.shutdown = threading.Event()
        self.heartbeat_stop = threading.Event()
        self.terminated_at: float | None = None
        self.flush_deadline: float | None = None
        self.summary: SummaryEvent | None = None
        self.error: ErrorEvent | None = None
        self.episodes_seen = 0
        self.points_delivered = 0
        self.outcome: Outcome | None = None
        self.ended = ""
        """How supervision ended: "finished", "stale" or "abandoned" (finish not delivered)."""
        self.thread = threading.Thread(target=self._main, name=f"run-{run.id}", daemon=True)
        self.heartbeat = threading.Thread(
            target=self._heartbeat_loop, name=f"run-{run.id}-heartbeat", daemon=True
        )

    @property
    def label(self) -> str:
        return f"run {self.run.id} attempt {self.run.attempt}"

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def start(self) -> None:
        self.thread.start()

    def join(self, timeout: float | None = None) -> None:
        self.thread.join(timeout)

    def request_shutdown(self) -> None:
        """The worker is stopping: end training, deliver for a while, finish retryable."""
        if not self.shutdown.is_set():
            self.flush_deadline = (
                time.monotonic() + self.options.grace_s + self.options.shutdown_flush_s
            )
            self.shutdown.set()

    def kill_now(self) -> None:
        """The worker must stop now: SIGKILL the process and stop delivering."""
        self.request_shutdown()
        self.flush_deadline = time.monotonic()
        if self.process is not None:
            self.process.kill()

    # -- the supervisor's thread ---------------------------------------------------------------

    def _main(self) -> None:
        try:
            self._supervise()
        except Exception as err:
            log.exception("%s: the worker failed while supervising it", self.label)
            if self.process is not None:
                self.process.kill()
            if not self.stale.is_set():
                self._finish(Outcome("failed", f"worker error: {err!r}", retryable=True))
        finally:
            self.heartbeat_stop.set()
            shutil.rmtree(self.run_dir / OUTGOING, ignore_errors=True)
            (self.run_dir / CHECKPOINT).unlink(missing_ok=True)
            self.on_exit(self)

    def _supervise(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        # The backend holds the run's checkpoints: never resume from one it does not know
        # (a folder of the same name may be left from another backend's database).
        shutil.rmtree(self.run_dir / OUTGOING, ignore_errors=True)
        (self.run_dir / CHECKPOINT).unlink(missing_ok=True)
        self.heartbeat.start()
        resume = False
        if self.run.checkpoint_episode is not None:
            fetched = self._retry(
                "download the checkpoint",
                lambda: self.api.download_checkpoint(self.run.id, self.run_dir / CHECKPOINT),
            )
            if fetched is Delivery.STALE:
                self.ended = "stale"
                return
            resume = fetched is True
            if not resume:
                log.warning(
                    "%s: the backend has no checkpoint for episode %s; starting from scratch",
                    self.label,
                    self.run.checkpoint_episode,
                )
        if self.shutdown.is_set():
            self._finish(self._shutdown_outcome())
            return
        spec_path = self.run_dir / "spec.json"
        spec_path.write_text(
            dumps(
                {
                    "algo": self.run.algo,
                    "scenario": self.run.scenario,
                    "seed": self.run.seed,
                    "overrides": self.run.config,
                    "out": str(self.run_dir),
                    "resume": resume,
                    "torch_threads": self.options.torch_threads,
                }
            )
        )
        stderr_path = self.run_dir / "stderr.log"
        self.process = process = self.executor.start(spec_path, stderr_path)
        log.info("%s: training in pid %s (%s)", self.label, process.pid, self.run_dir)
        reader = threading.Thread(
            target=self._read_events, args=(process,), name=f"run-{self.run.id}-events"
        )
        reader.daemon = True
        reader.start()

        while not self.outbox.drained and not self.stale.is_set() and not self._past_deadline():
            self._police()
            item = self.outbox.take(timeout=0.1)
            if item is not None and self._deliver(item) is Delivery.STALE:
                break
        if self.stale.is_set():
            process.kill()
            dropped = self.outbox.drop_all()
            process.wait()
            log.warning("%s: stale (409); training killed, %d points dropped", self.label, dropped)
            self.ended = "stale"
            return
        code = process.wait(0)
        while code is None:
            self._police()
            code = process.wait(0.1)
        reader.join(5.0)
        dropped = self.outbox.drop_all()
        if dropped:
            log.warning("%s: %d points not delivered before shutdown", self.label, dropped)
        self._finish(self._outcome(code, process))

    def _police(self) -> None:
        """Stops the process when the run is stale, cancelled, or the worker is stopping."""
        process = self.process
        if process is None:
            return
        if self.stale.is_set():
            process.kill()
            return
        if (self.cancel.is_set() or self.shutdown.is_set()) and self.terminated_at is None:
            log.info("%s: stopping training (SIGTERM)", self.label)
            process.terminate()
            self.terminated_at = time.monotonic()
        if (
            self.terminated_at is not None
            and time.monotonic() - self.terminated_at > self.options.grace_s
            and process.poll() is None
        ):
            log.warning(
                "%s: training ignored SIGTERM for %ss; SIGKILL", self.label, self.options.grace_s
            )
            process.kill()

    def _past_deadline(self) -> bool:
        return self.flush_deadline is not None and time.monotonic() > self.flush_deadline

    def _sleep(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while not self.stale.is_set() and not self._past_deadline():
            self._police()
            left = end - time.monotonic()
            if left <= 0:
                return
            self.stale.wait(min(left, 0.1))

    def _retry(self, what: str, call: Callable[[], T]) -> T | Delivery:
        """``call()``'s value, retried through transient failures; STALE or GAVE_UP if not."""
        backoff = Backoff(cap=self.options.retry_cap_s)
        failures = 0
        while True:
            if self.stale.is_set():
                return Delivery.STALE
            try:
                return call()
            except StaleAttemptError as err:
                log.warning("%s: %s refused (409): %s", self.label, what, err)
                self._go_stale()
                return Delivery.STALE
            except RequestRejectedError as err:
                log.error("%s: %s rejected, not retried: %s", self.label, what, err)
                return Delivery.GAVE_UP
            except ApiError as err:
                if self._past_deadline():
                    log.warning(
                        "%s: %s failed, not retried (shutting down): %s", self.label, what, err
                    )
                    return Delivery.GAVE_UP
                failures += 1
                delay = backoff.next()
                level = (
                    logging.WARNING if failures in (1, 10) or failures % 100 == 0 else logging.DEBUG
                )
                log.log(
                    level,
                    "%s: %s failed (try %d), retrying in %.1fs: %s",
                    self.label,
                    what,
                    failures,
                    delay,
                    err,
                )
                self._sleep(delay)

    def _deliver(self, item: Report | CheckpointUpload) -> Delivery:
        if isinstance(item, Report):
            answer = self._retry(
                f"report of {len(item.points)} points",
                lambda: self.api.report(self.run.id, self.run.attempt, item.points, item.frames),
            )
            if answer is True:
                self._cancel_requested("report")
            if not isinstance(answer, Delivery):
                self.points_delivered += len(item.points)
                return Delivery.DONE
            return answer
        uploaded = self._retry(
            f"checkpoint upload (episode {item.episode})",
            lambda: self.api.upload_checkpoint(
                self.run.id, self.run.attempt, item.episode, item.path
            ),
        )
        item.path.unlink(missing_ok=True)
        return Delivery.DONE if uploaded is None else uploaded

    def _outcome(self, code: int, process: RunProcess) -> Outcome:
        facts = {
            "exit_code": code,
            "episodes_reported": self.episodes_seen,
            "worker_id": self.api.worker_id,
        }
        summary = self.summary
        if code == 0 and summary is not None and not summary.stopped:
            return Outcome("succeeded", "", False, {**summary.summary, **facts})
        if summary is not None:
            facts.update(summary.summary)
        if self.cancel.is_set():
            return Outcome("failed", "cancelled at the backend's request", False, facts)
        if self.shutdown.is_set():
            return replace(self._shutdown_outcome(), summary=facts)
        if self.error is not None and self.error.kind == "config":
            return Outcome("failed", f"invalid run config: {self.error.message}", False, facts)
        if code < 0:
            headline = f"training process killed by {signal_name(-code)}"
        elif code == 0 and summary is not None:
            headline = "training process stopped by SIGTERM before the end of its budget"
        elif code == 0:
            headline = "training process exited without a summary"
        else:
            headline = f"training process exited with code {code}"
        tail = process.stderr_tail()
        reason = f"{headline}; last lines of its stderr:\n{tail}" if tail else headline
        return Outcome("failed", reason, True, facts)

    def _shutdown_outcome(self) -> Outcome:
        return Outcome(
            "failed", f"worker {self.api.worker_id} shut down before the run finished", True
        )

    def _finish(self, outcome: Outcome) -> None:
        self.heartbeat_stop.set()
        self.outcome = outcome
        done = self._retry(
            "finish",
            lambda: self.api.finish(
                self.run.id,
                self.run.attempt,
                outcome.status,
                outcome.reason,
                outcome.retryable,
                outcome.summary,
            ),
        )
        if done is None:
            self.ended = "finished"
            log.info(
                "%s: finished %s %s", self.label, outcome.status, outcome.reason.split("\n")[0]
            )
        elif done is Delivery.STALE:
            self.ended = "stale"
        else:
            self.ended = "abandoned"
            log.warning("%s: finish not delivered; left to the backend's lease sweeper", self.label)

    # -- the other two threads -----------------------------------------------------------------

    def _read_events(self, process: RunProcess) -> None:
        try:
            for line in process.events():
                try:
                    event = parse_event(line)
                except ValueError as err:
                    log.warning("%s: %s", self.label, err)
                    continue
                if isinstance(event, EpisodeEvent):
                    self.episodes_seen += 1
                    self.outbox.add_point(event.index, event.metrics)
                elif isinstance(event, TrajectoryEvent):
                    self.outbox.add_trajectory(event.episode, event.frames)
                elif isinstance(event, CheckpointEvent):
                    self.outbox.add_checkpoint(event.episode, event.path)
                elif isinstance(event, SummaryEvent):
                    self.summary = event
                else:
                    self.error = event
        except Exception:
            log.exception("%s: reading the training process's events failed", self.label)
        finally:
            self.outbox.close()

    def _heartbeat_loop(self) -> None:
        interval = max(0.05, min(self.run.lease_s / 3, 5.0))  # cancel lands within seconds
        while not self.heartbeat_stop.wait(interval):
            try:
                cancel = self.api.heartbeat(self.run.id, self.run.attempt)
            except StaleAttemptError as err:
                log.warning("%s: heartbeat refused (409), killing training: %s", self.label, err)
                self._go_stale()
                return
            except ApiError as err:
                log.warning("%s: heartbeat failed: %s", self.label, err)
                continue
            if cancel:
                self._cancel_requested("heartbeat")

    def _go_stale(self) -> None:
        self.stale.set()
        if self.process is not None:
            self.process.kill()

    def _cancel_requested(self, source: str) -> None:
        if not self.cancel.is_set():
            log.info("%s: the backend asked to cancel (%s)", self.label, source)
            self.cancel.set()
