"""``swarmdeck serve``: the experiment server with its embedded SQLite and a local worker.

    swarmdeck serve [--host 127.0.0.1] [--port 8000] [--data-dir data] [--workers 1]

Starts the backend (uvicorn), waits until it answers, then starts ``--workers`` local worker
processes with the worker token, and prints the dashboard's URL with the user token in its
fragment (the browser keeps it; it never reaches a server log). Ctrl-C stops everything.
Settings not on the command line come from the environment (backend/settings.py).
"""

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import uvicorn

from backend.app import create_app
from backend.settings import Settings


def _wait_healthy(url: str, server: uvicorn.Server, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.should_exit:
            raise SystemExit("swarmdeck serve: the server stopped while starting")
        try:
            if httpx.get(f"{url}/api/health", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise SystemExit(f"swarmdeck serve: no answer from {url}/api/health after {timeout:.0f} s")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdeck serve",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--host", help="bind address (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int)
    parser.add_argument(
        "--data-dir", "--data", dest="data", type=Path, help="data directory (default ./data)"
    )
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (0: none)")
    args = parser.parse_args(argv)
    try:
        settings = Settings.from_env()
    except ValueError as error:
        print(f"swarmdeck serve: error: {error}", file=sys.stderr)
        return 2
    if args.host:
        settings.host = args.host
    if args.port is not None:
        settings.port = args.port
    if args.data is not None:
        settings.data_dir = args.data
    if not 0 <= args.workers <= 64:
        parser.error("--workers: expected 0 to 64")
    app = create_app(settings)
    tokens = app.state.tokens
    server = uvicorn.Server(
        uvicorn.Config(
            app, host=settings.host, port=settings.port, log_level="warning", ws_max_size=1_000_000
        )
    )
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    url = f"http://{settings.host}:{settings.port}"
    _wait_healthy(url, server)
    env = {**os.environ, "SWARMDECK_WORKER_TOKEN": tokens["worker"]}
    workers = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "workers",
                "--api",
                url,
                "--worker-id",
                f"local-{i}",
                "--data",
                str(settings.data_dir / "worker"),
            ],
            env=env,
        )
        for i in range(args.workers)
    ]
    print(
        f"swarmdeck is serving {url}  (database: {app.state.db.url.split('://')[0]}, "
        f"data: {settings.data_dir.resolve()}, local workers: {len(workers)})"
    )
    print(f"open {settings.base_url}/#token={tokens['user']}")
    where = (
        "from SWARMDECK_ADMIN_TOKEN"
        if settings.user_token
        else f"kept in {settings.data_dir / 'tokens.json'}"
    )
    print(f"admin token (Bearer): {tokens['user']}  ({where})", flush=True)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    while not stop.is_set() and thread.is_alive():
        for i, process in enumerate(workers):
            if process.poll() is not None:  # a worker died: start it again
                print(f"local worker {i} exited with {process.returncode}; restarting", flush=True)
                workers[i] = subprocess.Popen(process.args, env=env)
        stop.wait(1.0)
    for process in workers:
        process.send_signal(signal.SIGTERM)
    for process in workers:
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
    server.should_exit = True
    thread.join(timeout=10)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
