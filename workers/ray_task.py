"""The node side of a Ray run: the Ray task that trains one claimed attempt on its node.

The task is the local worker in miniature: it runs the same ``RunSupervisor`` with a
``LocalExecutor`` for its one run, so the training process is ``python -m workers.runner`` on
the node, and heartbeats, reports, checkpoint uploads and the finish go to the backend over
HTTP with the worker token, exactly as from a local worker. A Ray node needs the project
installed, the backend's URL and nothing else: no database, no shared disk.

The task is a generator (a Ray streaming generator). Its first item says where it runs
(``TaskStarted``: node, pid), so the agent knows the task has left Ray's queue; its last item is
the ``TaskResult``: how supervision ended. ``ray.cancel`` (not forced) arrives as a
KeyboardInterrupt in the task's main thread: the supervisor then stops its training as a stopping
worker does (SIGTERM, deliver for a while, finish retryable), and any further interrupt is
absorbed until it has. A forced cancel kills the task's process; its training subprocess then
stops by itself at its next event, when the pipe to the supervisor is found closed.

Each attempt's folder on the node (``data_dir/runs/ID/attempt-N``) also holds ``ray-task.json``:
the node and pid of the Ray worker process that trains it.
"""

import json
import logging
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from workers.api import ClaimedRun, WorkerApi
from workers.executor import LocalExecutor
from workers.supervisor import RunOptions, RunSupervisor

log = logging.getLogger(__name__)

#: The file in an attempt's folder that names the Ray worker process training it.
TASK_FILE = "ray-task.json"


@dataclass(frozen=True)
class TaskSpec:
    """Everything a Ray task needs to train one claimed attempt (sent as the task's argument)."""

    api_url: str
    token: str
    worker_id: str
    """The agent's id; the task reports as ``<agent id>:ray-<pid>``."""
    run: ClaimedRun
    data_dir: str
    """Absolute path of the run folders on the node (created when missing)."""
    options: RunOptions
    log_level: str = "INFO"


@dataclass(frozen=True)
class TaskStarted:
    """The task's first item: it runs, here."""

    pid: int
    node_id: str
    node_ip: str
    hostname: str
    started_at: float
    """time.time() on the node when the task began."""


@dataclass(frozen=True)
class TaskResult:
    """The task's last item: how supervision of the attempt ended."""

    ended: str
    """"finished", "stale" or "abandoned" (RunSupervisor.ended)."""
    status: str = ""
    reason: str = ""
    retryable: bool = False
    summary: dict[str, Any] = field(default_factory=dict)
    interrupted: bool = False
    """True when ``ray.cancel`` interrupted the task."""


def node_identity() -> tuple[str, str]:
    """(node id, node IP) of the Ray node this process runs on; empty outside Ray."""
    import ray

    try:
        node_id = ray.get_runtime_context().get_node_id()
        return str(node_id), str(ray.util.get_node_ip_address())  # type: ignore[no-untyped-call]
    except Exception:  # not in a Ray worker: the task is called directly (tests)
        return "", ""


def configure_logging(level: str) -> None:
    """Our loggers to the task's stderr, which Ray forwards to the agent (log_to_driver)."""
    logger = logging.getLogger("workers")
    if not logger.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        logger.addHandler(handler)
        logger.propagate = False
    logger.setLevel(level)
    logging.getLogger("httpx").setLevel(logging.WARNING)


def supervise_to_end(supervisor: RunSupervisor) -> bool:
    """Joins the supervisor; a KeyboardInterrupt (ray.cancel) asks it to stop. True if one came."""
    interrupted = False
    supervisor.start()
    while True:
        try:
            while supervisor.thread.is_alive():
                supervisor.join(0.5)
            return interrupted
        except KeyboardInterrupt:
            if not interrupted:
                log.info("%s: cancelled through Ray; stopping training", supervisor.label)
            interrupted = True
            supervisor.request_shutdown()


def train_claimed_run(spec: TaskSpec) -> Any:
    """The Ray task's body (a generator): yields TaskStarted, then the TaskResult, as dicts."""
    configure_logging(spec.log_level)
    node_id, node_ip = node_identity()
    started = TaskStarted(
        pid=os.getpid(),
        node_id=node_id,
        node_ip=node_ip,
        hostname=socket.gethostname(),
        started_at=time.time(),
    )
    run = spec.run
    run_dir = Path(spec.data_dir) / "runs" / str(run.id) / f"attempt-{run.attempt}"
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / TASK_FILE).write_text(json.dumps(asdict(started)))
    yield asdict(started)
    worker_id = f"{spec.worker_id[:100]}:ray-{os.getpid()}"  # the backend takes 128 characters
    api = WorkerApi(spec.api_url, spec.token, worker_id)
    try:
        supervisor = RunSupervisor(api, LocalExecutor(), run, Path(spec.data_dir), spec.options)
        interrupted = supervise_to_end(supervisor)
    finally:
        api.close()
    outcome = supervisor.outcome
    result = TaskResult(ended=supervisor.ended, interrupted=interrupted)
    if outcome is not None:
        result = TaskResult(
            ended=supervisor.ended,
            status=outcome.status,
            reason=outcome.reason,
            retryable=outcome.retryable,
            summary=outcome.summary,
            interrupted=interrupted,
        )
    yield asdict(result)


def warm_up() -> int:
    """A no-op task that starts a Ray worker process and imports this module in it."""
    time.sleep(0.2)  # overlap with the other warm-ups, so each gets a process of its own
    return os.getpid()
