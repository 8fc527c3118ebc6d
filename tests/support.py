"""Helpers the test folders share: a free loopback port, a fresh empty database, a real
backend process started and stopped, and a coroutine run on an event loop of its own."""

import asyncio
import concurrent.futures
import contextlib
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Coroutine, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import httpx
import psycopg

ROOT = Path(__file__).resolve().parents[1]

POSTGRES = "postgresql://postgres@127.0.0.1:5432/test"


T = TypeVar("T")


def run_coroutine(coroutine: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run`` on a thread of its own. A pytest-xdist worker that has run the browser
    tests keeps their session's Playwright, and with it an event loop running on its main
    thread, where ``asyncio.run`` refuses to start."""
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(asyncio.run, coroutine).result()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


@contextmanager
def fresh_database(kind: str, folder: Path, prefix: str = "t") -> Iterator[str]:
    """The URL of an empty database: a new SQLite file in ``folder``, or a new schema on the
    real PostgreSQL server, dropped afterwards."""
    if kind == "sqlite":
        yield f"sqlite:///{folder / f'{prefix}.db'}"
        return
    schema = f"{prefix}_" + secrets.token_hex(6)
    with psycopg.connect(POSTGRES, autocommit=True) as connection:
        connection.execute(f"CREATE SCHEMA {schema}")
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/test?options=-csearch_path%3D{schema}"
    finally:
        with psycopg.connect(POSTGRES, autocommit=True) as connection:
            connection.execute(f"DROP SCHEMA {schema} CASCADE")


def start_backend(
    data_dir: Path,
    log_path: Path,
    env: Mapping[str, str],
    *,
    port: int | None = None,
    workers: int = 0,
    new_session: bool = True,
    timeout: float = 60.0,
) -> tuple["subprocess.Popen[bytes]", str]:
    """``python -m backend`` on 127.0.0.1 (a free port unless ``port``) with ``workers``
    local worker slots, its output appended to ``log_path``; returns the process and its URL
    once /api/health answers. Fails with the log's tail if it exits or does not answer in
    ``timeout`` s. ``new_session`` puts it in its own process group (``stop_group``)."""
    port = port or free_port()
    with log_path.open("ab") as log:
        process = subprocess.Popen(
            [
                *(sys.executable, "-m", "backend", "--port", str(port)),
                *("--data-dir", str(data_dir), "--workers", str(workers)),
            ],
            cwd=ROOT,
            env=dict(env),
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=new_session,
        )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    while True:
        if process.poll() is not None:
            raise AssertionError(f"backend exited at start:\n{log_path.read_text()[-4000:]}")
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                return process, url
        if time.monotonic() > deadline:
            process.kill()
            process.wait(10)
            raise AssertionError(
                f"backend not healthy after {timeout} s:\n{log_path.read_text()[-4000:]}"
            )
        time.sleep(0.1)


def stop_group(process: "subprocess.Popen[Any]", timeout: float = 40.0) -> None:
    """SIGTERM to the process's group (its local workers and trainers too), then SIGKILL if
    it lingers past ``timeout`` s."""
    if process.poll() is not None:
        return
    os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=timeout)


def wait_for(condition: Any, timeout: float, what: str) -> None:
    """Poll ``condition()`` every 0.2 s until it is true; fail naming ``what`` after
    ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout} s: {what}")
        time.sleep(0.2)
