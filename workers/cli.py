"""``python -m workers`` (or ``swarmdeck worker``): start a worker agent.

    python -m workers --api http://127.0.0.1:8000 --token T [--slots N] [--data DIR]

The token may come from SWARMDECK_WORKER_TOKEN instead of --token. The first claim checks the
URL and the token: an unreachable backend (after --connect-timeout seconds of tries) or a
refused token ends the command with an error that says which. After that the agent rides out
backend restarts. SIGINT/SIGTERM stop it cleanly (a second one kills its runs at once).
"""

import argparse
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType

from workers.agent import Agent, AgentOptions, default_worker_id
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
    p.add_argument("--slots", type=int, default=1, help="runs trained at once (default 1)")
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
        help="seconds to keep trying the first contact with the backend (default 30)",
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
    if args.slots < 1:
        print(f"workers: error: --slots must be >= 1, got {args.slots}", file=sys.stderr)
        return 2
    threads = args.threads
    if threads is None and args.slots > 1:
        threads = max(1, (os.cpu_count() or 1) // args.slots)
    options = AgentOptions(
        slots=args.slots,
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
    log.info(
        "worker %s on %s with %d slot(s), data in %s",
        api.worker_id,
        api.base_url,
        args.slots,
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
    return codes[0] if codes else 1


def signal_name(signum: int) -> str:
    return signal.Signals(signum).name
