"""The head side of Ray scale-out: claim runs, submit each as a Ray task, watch it, cancel it.

    swarmdeck worker --api URL --token T --ray ADDRESS      (or --ray with $RAY_ADDRESS)

``RayAgent`` is the worker's claim loop (workers.agent) with a ``RayRun`` per claimed attempt in
place of a local supervisor. The task itself (workers.ray_task) trains on its node and reports
to the backend over HTTP; this side never touches the run's data. What a ``RayRun`` does:

- **Resources.** The run's config decides them (``resources_for``): ``device: cuda`` asks for
  one GPU and one CPU; a CPU run asks for one CPU per 1,024 parallel envs (``n_envs``), at least
  1 and at most 4, and never more than the largest node has. The training uses as many torch
  threads as it has CPUs. A run that no alive node could ever hold (a GPU run on a cluster
  without GPUs) is failed at once, not retryable, with the resources it asked for.
- **Retries.** Ray's are off (``max_retries=0``, ``retry_exceptions=False``): whether an attempt
  is tried again is the backend's lease-and-attempt logic, not Ray's.
- **Lease.** While the task waits in Ray's queue and while it runs, this side heartbeats the
  attempt too (the task's own supervisor heartbeats as well). A dead task does not keep a lease:
  its ObjectRef fails, and this side finishes the attempt.
- **Cancel.** A cancelled (or re-queued) attempt is stale at the backend. A running task's
  supervisor usually hears the 409 first, at its next report, and stops its training; this side
  hears it at its next heartbeat (at most 5 s) and cancels the task with ``ray.cancel``
  whatever it is doing: a task still waiting in Ray's queue leaves it, a running one is
  interrupted and its supervisor stops the training (SIGTERM, SIGKILL after the grace). A task
  still there ``grace_s + shutdown_flush_s + 5`` seconds later is cancelled with
  ``force=True``, which kills its Ray worker process.
- **Death.** A task whose worker process, node or object died (WorkerCrashedError,
  NodeDiedError, OutOfMemoryError, ObjectLostError, any other RayError) is finished here:
  failed, retryable, the reason naming the Ray error, so the backend re-queues the attempt
  (resuming from its last checkpoint) or, when its attempts are used, fails the run with it.
- **Stop.** ``request_shutdown`` cancels the task (not forced): the task's supervisor finishes
  its attempt failed-retryable as a stopping local worker does, and this side makes sure of it.
  A task that does not end within the grace above is forced like any other, and its run is
  handed back all the same. The task's stream is only ever read with a bound (the poll
  interval): a blocking read once hung the agent, under load, past its own grace.
  A driver that exits takes its tasks with it (Ray's ownership); their leases then expire.
"""

import json
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, cast

import ray
from ray.exceptions import RayError, RayTaskError, TaskCancelledError

from workers.agent import AgentOptions, ClaimLoop
from workers.api import (
    ApiError,
    Backoff,
    ClaimedRun,
    RequestRejectedError,
    StaleAttemptError,
    WorkerApi,
)
from workers.ray_task import TaskResult, TaskSpec, TaskStarted, train_claimed_run, warm_up

log = logging.getLogger(__name__)

#: The remote version of the task (a streaming generator); options are set per run.
REMOTE_TASK = ray.remote(train_claimed_run)
REMOTE_WARM_UP = ray.remote(warm_up)

ENVS_PER_CPU = 1024
MAX_CPUS_PER_RUN = 4


@dataclass(frozen=True)
class RunResources:
    """What one run asks Ray for."""

    num_cpus: int
    num_gpus: int

    def __str__(self) -> str:
        return f"CPU {self.num_cpus}, GPU {self.num_gpus}"


def run_settings(run: ClaimedRun) -> tuple[str, int]:
    """(device, n_envs) of the run: its config over the algorithm's defaults."""
    from swarmdeck.algos import learner_config  # torch-free

    try:
        config, _ = learner_config(run.algo, run.config)
    except ValueError:  # the runner will report the bad config itself
        return str(run.config.get("device", "cpu")), 1
    return config.device, config.n_envs


def resources_for(run: ClaimedRun, largest_node_cpus: float = MAX_CPUS_PER_RUN) -> RunResources:
    """The rule of the module's docstring: GPU runs 1 GPU + 1 CPU, CPU runs by n_envs."""
    device, n_envs = run_settings(run)
    if device.startswith("cuda"):
        return RunResources(num_cpus=1, num_gpus=1)
    wanted = min(MAX_CPUS_PER_RUN, max(1, math.ceil(n_envs / ENVS_PER_CPU)))
    return RunResources(num_cpus=max(1, min(wanted, int(largest_node_cpus))), num_gpus=0)


@dataclass(frozen=True)
class NodeCapacity:
    """One alive node's total resources."""

    address: str
    cpus: float
    gpus: float


def alive_nodes() -> list[NodeCapacity]:
    """The cluster's alive nodes (ray.nodes())."""
    nodes = cast(list[dict[str, Any]], ray.nodes())  # type: ignore[no-untyped-call]
    return [
        NodeCapacity(
            address=str(node.get("NodeManagerAddress", "?")),
            cpus=float(node["Resources"].get("CPU", 0.0)),
            gpus=float(node["Resources"].get("GPU", 0.0)),
        )
        for node in nodes
        if node.get("Alive")
    ]


def unschedulable_reason(resources: RunResources, nodes: list[NodeCapacity]) -> str | None:
    """Why no alive node could ever hold ``resources``; None when one could."""
    if any(n.cpus >= resources.num_cpus and n.gpus >= resources.num_gpus for n in nodes):
        return None
    described = "; ".join(f"{n.address}: CPU {n.cpus:g}, GPU {n.gpus:g}" for n in nodes)
    return (
        f"no alive node of the Ray cluster can hold the run ({resources}); "
        f"nodes: {described or 'none'}"
    )


def describe_ray_error(err: BaseException) -> str:
    """``WorkerCrashedError: The worker died unexpectedly ...`` (first line of its message)."""
    name = type(err).__name__
    if isinstance(err, RayTaskError):  # the task raised: name what it raised
        cause: BaseException = err.cause
        name, err = f"RayTaskError({type(cause).__name__})", cause
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return f"{name}: {lines[0]}" if lines else name


@dataclass(frozen=True)
class RayOptions:
    """How the agent uses the cluster (the command line sets these)."""

    address: str
    log_level: str = "INFO"
    poll_s: float = 0.5
    """How often a RayRun looks at its task."""


class RayRun:
    """One claimed attempt as a Ray task, watched from the agent (see the module's docstring)."""

    def __init__(
        self,
        api: WorkerApi,
        token: str,
        run: ClaimedRun,
        agent_options: AgentOptions,
        ray_options: RayOptions,
        on_exit: Callable[["RayRun"], None] = lambda ray_run: None,
    ) -> None:
        self.api = api
        self.token = token
        self.run = run
        self.agent_options = agent_options
        self.ray_options = ray_options
        self.on_exit = on_exit
        self.resources: RunResources | None = None
        self.task: Any = None
        """The task's ObjectRefGenerator, once submitted."""
        self.submitted_at: float | None = None
        self.started: TaskStarted | None = None
        self.result: TaskResult | None = None
        self.error: str = ""
        self.cancel_reason = ""
        self.cancelled_at: float | None = None
        self.forced = False
        self.ended = ""
        """"finished" (by the task), "stale", "failed here", "shut down" or "abandoned"."""
        self.shutdown = threading.Event()
        self.killed = threading.Event()
        self.thread = threading.Thread(target=self._main, name=f"ray-run-{run.id}", daemon=True)

    @property
    def label(self) -> str:
        return f"run {self.run.id} attempt {self.run.attempt}"

    @property
    def dispatch_s(self) -> float | None:
        """Seconds from submission to the task's first line on its node."""
        if self.submitted_at is None or self.started is None:
            return None
        return self.started.started_at - self.submitted_at

    def start(self) -> None:
        self.thread.start()

    def join(self, timeout: float | None = None) -> None:
        self.thread.join(timeout)

    def request_shutdown(self) -> None:
        self.shutdown.set()

    def kill_now(self) -> None:
        self.killed.set()
        self.shutdown.set()

    # -- the watcher's thread ------------------------------------------------------------------

    def _main(self) -> None:
        try:
            self._watch()
        except Exception as err:
            log.exception("%s: watching its Ray task failed", self.label)
            self._cancel("the agent failed", force=True)
            self._finish_here(f"the worker's Ray agent failed: {err!r}", retryable=True)
        finally:
            self.on_exit(self)

    def _watch(self) -> None:
        nodes = alive_nodes()
        largest = max((n.cpus for n in nodes), default=float(MAX_CPUS_PER_RUN))
        self.resources = resources = resources_for(self.run, largest)
        reason = unschedulable_reason(resources, nodes)
        if reason is not None:
            self._finish_here(reason, retryable=False)
            return
        if self.shutdown.is_set():  # stopping before the task was even submitted
            self._finish_here(self._shutdown_reason(), retryable=True)
            return
        spec = TaskSpec(
            api_url=self.api.base_url,
            token=self.token,
            worker_id=self.api.worker_id,
            run=self.run,
            data_dir=str(self.agent_options.data_dir.resolve()),
            options=replace(self.agent_options.run, torch_threads=resources.num_cpus),
            log_level=self.ray_options.log_level,
        )
        self.submitted_at = time.time()
        self.task = REMOTE_TASK.options(
            num_cpus=resources.num_cpus,
            num_gpus=resources.num_gpus,
            max_retries=0,
            retry_exceptions=False,
            name=f"swarmdeck-run-{self.run.id}-attempt-{self.run.attempt}",
        ).remote(spec)
        log.info("%s: submitted to Ray (%s)", self.label, resources)
        heartbeat_every = max(0.05, min(self.run.lease_s / 3, 5.0))
        next_heartbeat = time.monotonic() + heartbeat_every
        while True:
            if self._take_item():  # waits up to poll_s for the task's next item
                return
            if self.killed.is_set():
                self._cancel("the worker is being killed", force=True)
                self.ended = "abandoned"
                return
            if self.shutdown.is_set() and self.cancelled_at is None:
                self._cancel("the worker is stopping")
            if time.monotonic() >= next_heartbeat:
                next_heartbeat = time.monotonic() + heartbeat_every
                self._heartbeat()
            self._escalate()

    def _take_item(self) -> bool:
        """Reads the task's next item if it comes within the poll interval; True once the task
        has ended (result, error or end).

        The read is bounded: ``next()`` on the stream blocks, and after a cancel the stream can
        end long before the task's return object exists. Under load that happened (the agent
        then hung in ``next()`` past its 90 s grace and never forced the cancel). A read that
        times out returns False, so the loop goes on heartbeating and escalating.
        ``_next_sync(timeout_s)`` is the bounded ``next()`` of Ray's ObjectRefGenerator (private,
        hence the pinned Ray version; a nil ref means nothing yet)."""
        try:
            ref = self.task._next_sync(timeout_s=self.ray_options.poll_s)
        except StopIteration:
            return self._ended_without_result()
        if ref.is_nil():
            return False
        try:
            item = ray.get(ref)
        except TaskCancelledError as err:
            return self._cancelled(err)
        except RayError as err:
            self.error = describe_ray_error(err)
            if self.shutdown.is_set() and self.cancelled_at is not None:
                # The task ignored our cancel as the worker stops, and was forced: its Ray
                # worker was killed. The run goes back to the queue all the same.
                return self._handed_back("forced to end by the stop of the worker")
            self._task_died()
            return True
        if self.started is None:
            self.started = TaskStarted(**item)
            log.info(
                "%s: Ray task started on node %s (%s) in pid %d, %.2fs after submission",
                self.label,
                self.started.node_ip or self.started.hostname,
                self.started.node_id[:12],
                self.started.pid,
                self.dispatch_s or 0.0,
            )
            return False
        self.result = TaskResult(**item)
        self.ended = self.result.ended
        log.info(
            "%s: Ray task ended: %s %s %s",
            self.label,
            self.result.ended,
            self.result.status,
            self.result.reason.split("\n")[0],
        )
        return True

    def _ended_without_result(self) -> bool:
        if self.result is not None:
            return True
        if self.shutdown.is_set() and self.cancelled_at is not None:
            # Our own cancel, as the worker stops, can end the task's stream before it
            # yields its result: that is the hand-back, not a death.
            return self._handed_back("ended by the stop of the worker")
        self.error = "the Ray task ended without a result"
        self._task_died()
        return True

    def _cancelled(self, err: TaskCancelledError) -> bool:
        if self.cancelled_at is None:  # cancelled by someone else (ray CLI, dashboard)
            self.error = describe_ray_error(err)
            self._task_died()
        elif self.shutdown.is_set():
            return self._handed_back("cancelled (the worker is stopping)")
        else:
            log.info("%s: Ray task cancelled (%s)", self.label, self.cancel_reason)
            self.ended = "stale"
        return True

    def _task_died(self) -> None:
        where = ""
        if self.started is not None:
            node = self.started.node_ip or self.started.hostname
            where = f" on node {node} (pid {self.started.pid})"
        log.warning("%s: Ray task failed%s: %s", self.label, where, self.error)
        self._finish_here(f"Ray task failed{where}: {self.error}", retryable=True)

    def _handed_back(self, how: str) -> bool:
        """The task ended because the worker stops: the attempt is finished failed-retryable,
        so that the backend queues the run again at once. True: the task has ended."""
        log.info("%s: Ray task %s", self.label, how)
        self._finish_here(self._shutdown_reason(), retryable=True)
        self.ended = "shut down"
        return True

    def _shutdown_reason(self) -> str:
        return f"worker {self.api.worker_id} shut down before the run finished"

    def _heartbeat(self) -> None:
        try:
            cancel = self.api.heartbeat(self.run.id, self.run.attempt)
        except StaleAttemptError as err:
            if self.cancelled_at is None:
                log.info("%s: the backend refused the attempt (409): %s", self.label, err)
                # Also when the task has just finished the run itself: a cancel then only
                # interrupts its return, and the backend already has the attempt's end.
                self._cancel("the attempt is over at the backend (cancelled or re-queued)")
            return
        except ApiError as err:
            log.warning("%s: heartbeat failed: %s", self.label, err)
            return
        if cancel:
            self._cancel("the backend asked to cancel")

    def _cancel(self, reason: str, force: bool = False) -> None:
        if self.task is None:
            return
        if self.cancelled_at is None:
            self.cancel_reason = reason
            self.cancelled_at = time.monotonic()
            log.info("%s: cancelling its Ray task (%s)", self.label, reason)
        if force:
            self.forced = True
        try:
            ray.cancel(self.task, force=force)
        except Exception as err:  # already gone, or the cluster is unreachable
            log.debug("%s: ray.cancel: %r", self.label, err)

    def _escalate(self) -> None:
        """Forces a cancel that the task has not obeyed within its grace."""
        if self.cancelled_at is None or self.forced:
            return
        options = self.agent_options.run
        if time.monotonic() - self.cancelled_at > options.grace_s + options.shutdown_flush_s + 5:
            log.warning("%s: the Ray task ignored the cancel; forcing it", self.label)
            self._cancel(self.cancel_reason, force=True)

    def _finish_here(self, reason: str, retryable: bool) -> None:
        """Finishes the attempt failed from the agent (a 409 means it is already over)."""
        backoff = Backoff(cap=self.agent_options.run.retry_cap_s)
        deadline = time.monotonic() + max(10.0, self.run.lease_s)
        while True:
            try:
                self.api.finish(self.run.id, self.run.attempt, "failed", reason, retryable, {})
            except StaleAttemptError:
                self.ended = self.ended or "stale"
                return
            except RequestRejectedError as err:
                log.error("%s: finish rejected: %s", self.label, err)
                self.ended = "abandoned"
                return
            except ApiError as err:
                if time.monotonic() > deadline or self.killed.is_set():
                    log.warning(
                        "%s: finish not delivered (%s); left to the sweeper", self.label, err
                    )
                    self.ended = "abandoned"
                    return
                time.sleep(backoff.next())
                continue
            self.ended = "failed here"
            log.info("%s: finished failed (%s)", self.label, reason.split("\n")[0])
            return


class RayAgent(ClaimLoop[RayRun]):
    """Claims runs and trains each as a Ray task on the cluster ``ray.init`` connected to."""

    def __init__(
        self, api: WorkerApi, token: str, options: AgentOptions, ray_options: RayOptions
    ) -> None:
        super().__init__(api, options)
        self.token = token
        self.ray_options = ray_options

    def supervise(self, run: ClaimedRun) -> RayRun:
        return RayRun(self.api, self.token, run, self.options, self.ray_options, self._ended)


def wait_for_address(address: str, timeout_s: float) -> None:
    """Waits until ``host:port`` accepts TCP connections (ConnectionError after ``timeout_s``).

    ``ray.init`` on an address where nothing listens retries for minutes; this answers first.
    Addresses that are not ``host:port`` ("auto", "ray://...") are left to Ray.
    """
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "://" in address:
        return
    deadline = time.monotonic() + timeout_s
    backoff = Backoff(0.2, 2.0)
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=2.0):
                return
        except OSError as err:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ConnectionError(f"nothing answers at {address}: {err}") from err
            time.sleep(min(backoff.next(), left))


def connect(address: str, timeout_s: float) -> dict[str, float]:
    """Connects this process to the Ray cluster; returns its total resources."""
    wait_for_address(address, timeout_s)
    ray.init(address=address, log_to_driver=True, logging_level=logging.WARNING)
    return {k: float(v) for k, v in ray.cluster_resources().items()}


def warm_up_workers(count: int, timeout_s: float = 10.0) -> int:
    """Starts up to ``count`` Ray worker processes for this agent; returns how many came up.

    A new driver's first tasks wait for Ray to start worker processes for it (1-3 s here); run
    at start-up, this takes that wait out of the first runs' dispatch. Best effort: warm-ups
    still waiting for CPUs after ``timeout_s`` are cancelled.
    """
    refs = [
        REMOTE_WARM_UP.options(num_cpus=1, max_retries=0, name="swarmdeck-warm-up").remote()
        for _ in range(count)
    ]
    ready, waiting = ray.wait(refs, num_returns=len(refs), timeout=timeout_s)
    for ref in waiting:
        ray.cancel(ref)
    return len(set(ray.get(ready)))


def default_slots(resources: dict[str, float]) -> int:
    """Runs in flight by default: one per CPU of the cluster (at least 1)."""
    return max(1, int(resources.get("CPU", 1.0)))


def describe_cluster(resources: dict[str, float]) -> str:
    keep = {k: v for k, v in resources.items() if k in ("CPU", "GPU")}
    return json.dumps(keep, sort_keys=True)
