"""``python -m workers`` (or ``swarmdeck worker``): start a worker agent.

    python -m workers --api http://127.0.0.1:8000 --token T [--slots N] [--data DIR]
    python -m workers --api http://HOST:8000 --token T --ray HOST:6379 [--slots N]

The token may come from SWARMDECK_WORKER_TOKEN instead of --token. The first claim checks the
URL and the token: an unreachable backend (after --connect-timeout seconds of tries) or a
refused token ends the command with an error that says which. After that the agent rides out
backend restarts. SIGINT/SIGTERM stop it cleanly (a second one kills its runs at once).

With ``--ray ADDRESS`` (or ``--ray`` alone and RAY_ADDRESS set) each claimed run becomes a Ray
task on that cluster (workers.ray_executor); --slots then defaults to the cluster's CPU count,
and each run's torch threads follow its Ray CPUs instead of --threads. The cluster must be
reachable within --connect-timeout seconds.
"""

import argparse
import logging
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from types import FrameType
from typing import Any

from workers.agent import Agent, AgentOptions, ClaimLoop, default_worker_id
from workers.api import (
    Backoff,
    ClaimedRun,
    RequestRejectedError,
    TokenRefusedError,
    TransientError,
    WorkerApi,
)
from workers.supervisor import RunOptions

TOKEN_VARIABLE = "SWARMDECK_WORKER_TOKEN"
RAY_VARIABLE = "RAY_ADDRESS"
RAY_FROM_ENVIRONMENT = ""

log = logging.getLogger("workers")


class StartupError(Exception):
    """The agent cannot start; the message says what is wrong."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m workers",
        description="Claim queued swarmdeck runs from the backend and train them.",
    )
    p.add_argument(
        "--api", required=True, help="the backend's base URL, e.g. http://127.0.0.1:8000"
    )
    p.add_argument("--token", help=f"the worker token (default: ${TOKEN_VARIABLE})")
    p.add_argument(
        "--slots",
        type=int,
        help="runs trained at once (default 1; with --ray, the cluster's CPU count)",
    )
    p.add_argument(
        "--ray",
        nargs="?",
        const=RAY_FROM_ENVIRONMENT,
        metavar="ADDRESS",
        help=f"train each run as a task on this Ray cluster (alone: ${RAY_VARIABLE})",
    )
    p.add_argument("--data", default="data/worker", help="run folders (default ./data/worker)")
    p.add_argument("--worker-id", help="name in the backend's records (default host-pid)")
    p.add_argument(
        "--threads",
        type=int,
        help="torch threads per training process (default: CPU cores / slots when slots > 1)",
    )
    p.add_argument(
        "--grace",
        type=float,
        default=10.0,
        help="seconds between SIGTERM and SIGKILL for a run being stopped (default 10)",
    )
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=30.0,
        help="seconds to keep trying the first contact with the backend, and with the Ray "
        "cluster under --ray (default 30)",
    )
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def first_claim(api: WorkerApi, connect_timeout_s: float) -> ClaimedRun | None:
    """The first claim, which also checks the URL and the token (StartupError if wrong)."""
    url = api.base_url
    deadline = time.monotonic() + connect_timeout_s
    backoff = Backoff(0.5, 5.0)
    while True:
        try:
            return api.claim()
        except TokenRefusedError as err:
            raise StartupError(
                f"the backend at {url} refused the worker token ({err}); "
                f"check --token or ${TOKEN_VARIABLE}",
                2,
            ) from err
        except RequestRejectedError as err:
            raise StartupError(
                f"the backend at {url} rejected the worker's claim ({err}); "
                "is --api the server's base URL (without /api)?",
                2,
            ) from err
        except TransientError as err:
            left = deadline - time.monotonic()
            if left <= 0:
                raise StartupError(
                    f"the backend at {url} is unreachable ({err}); is it running, and is "
                    "--api right?",
                    1,
                ) from err
            delay = min(backoff.next(), left)
            log.warning("waiting for the backend at %s (%s); retrying in %.1fs", url, err, delay)
            time.sleep(delay)


def dump_threads(signum: int, frame: FrameType | None) -> None:
    """Every thread's stack to stderr. A Python handler, run in the main thread with the
    interpreter's lock held, rather than faulthandler's C one: that one walks the threads
    without the lock and can crash the process when a thread exits meanwhile (CPython
    issue 116008; a worker's run threads end whenever a run does)."""
    names = {thread.ident: thread.name for thread in threading.enumerate()}
    for ident, stack in sys._current_frames().items():
        print(f"Thread 0x{ident:016x} ({names.get(ident, 'unnamed')}):", file=sys.stderr)
        traceback.print_stack(stack, file=sys.stderr)
    sys.stderr.flush()


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``python -m workers`` / ``swarmdeck worker``; returns the exit code."""
    args = parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    if args.log_level != "DEBUG":
        logging.getLogger("httpx").setLevel(logging.WARNING)  # not a line per request
    token = args.token or os.environ.get(TOKEN_VARIABLE)
    if not token:
        print(
            f"workers: error: no worker token: pass --token or set ${TOKEN_VARIABLE}",
            file=sys.stderr,
        )
        return 2
    if args.slots is not None and args.slots < 1:
        print(f"workers: error: --slots must be >= 1, got {args.slots}", file=sys.stderr)
        return 2
    ray_address: str | None = None
    slots = args.slots or 1
    if args.ray is not None:
        try:
            ray_address, cluster_slots = connect_ray(args.ray, args.connect_timeout)
        except StartupError as err:
            print(f"workers: error: {err}", file=sys.stderr)
            return err.code
        slots = args.slots or cluster_slots
        warm_up_ray(min(slots, cluster_slots))
    threads = args.threads
    if threads is None and slots > 1:
        threads = max(1, (os.cpu_count() or 1) // slots)
    options = AgentOptions(
        slots=slots,
        data_dir=Path(args.data),
        run=RunOptions(grace_s=args.grace, torch_threads=threads),
    )
    api = WorkerApi(args.api, token, args.worker_id or default_worker_id())
    try:
        first = first_claim(api, args.connect_timeout)
    except StartupError as err:
        print(f"workers: error: {err}", file=sys.stderr)
        api.close()
        return err.code
    except KeyboardInterrupt:
        api.close()
        return 130
    agent: ClaimLoop[Any]
    if ray_address is not None:
        from workers.ray_executor import RayAgent, RayOptions

        agent = RayAgent(api, token, options, RayOptions(ray_address, args.log_level))
    else:
        agent = Agent(api, options)
    signals_seen = 0

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal signals_seen
        signals_seen += 1
        if signals_seen == 1:
            log.info("%s: stopping (again to kill the runs at once)", signal_name(signum))
            agent.stop()
        else:
            agent.kill()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # SIGUSR1 writes every thread's stack to stderr, for a worker that does not stop.
    signal.signal(signal.SIGUSR1, dump_threads)
    log.info(
        "worker %s on %s with %d slot(s)%s, data in %s",
        api.worker_id,
        api.base_url,
        slots,
        "" if ray_address is None else f" on the Ray cluster at {ray_address}",
        args.data,
    )
    # The claim loop runs in a thread and the main thread only joins it, so the signal handler
    # (which runs in the main thread) never waits on a lock that the interrupted code holds.
    codes: list[int] = []
    loop = threading.Thread(target=lambda: codes.append(agent.run(first)), name="claim-loop")
    loop.start()
    try:
        while loop.is_alive():
            loop.join(0.5)
    finally:
        api.close()
        if ray_address is not None:
            import ray

            ray.shutdown()
    return codes[0] if codes else 1


def warm_up_ray(count: int) -> None:
    """Starts Ray worker processes before the first claim (workers.ray_executor)."""
    from workers import ray_executor

    started = time.monotonic()
    warmed = ray_executor.warm_up_workers(count)
    log.info("warmed up %d Ray worker process(es) in %.1fs", warmed, time.monotonic() - started)


def connect_ray(address: str, connect_timeout_s: float) -> tuple[str, int]:
    """Connects to the Ray cluster; returns its address and the default slots (StartupError)."""
    address = address or os.environ.get(RAY_VARIABLE, "")
    if not address:
        raise StartupError(f"no Ray address: pass --ray ADDRESS or set ${RAY_VARIABLE}", 2)
    try:
        from workers import ray_executor
    except ImportError as err:
        raise StartupError(
            f"--ray needs Ray installed ({err}); install the extra: pip install 'swarmdeck[ray]'",
            2,
        ) from err
    try:
        resources = ray_executor.connect(address, connect_timeout_s)
    except Exception as err:
        raise StartupError(f"cannot connect to the Ray cluster at {address}: {err}", 1) from err
    log.info(
        "connected to the Ray cluster at %s: %s", address, ray_executor.describe_cluster(resources)
    )
    return address, ray_executor.default_slots(resources)


def signal_name(signum: int) -> str:
    return signal.Signals(signum).name
