"""``python -m workers``: clear errors for a wrong URL or token, a clean stop on SIGTERM."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support import free_port
from tests.workers.conftest import TINY, wait_until
from tests.workers.fake_backend import TOKEN, FakeBackend, FakeRun
from workers.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_a_refused_token_is_named(
    backend: tuple[FakeBackend, str], capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["--api", backend[1], "--token", "wrong", "--connect-timeout", "0"])
    assert code == 2
    err = capsys.readouterr().err
    assert "refused the worker token" in err
    assert "401" in err
    assert "SWARMDECK_WORKER_TOKEN" in err


def test_an_unreachable_backend_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    url = f"http://127.0.0.1:{free_port()}"
    code = main(["--api", url, "--token", TOKEN, "--connect-timeout", "0"])
    assert code == 1
    err = capsys.readouterr().err
    assert f"the backend at {url} is unreachable" in err


def test_a_wrong_base_url_is_named(
    backend: tuple[FakeBackend, str], capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["--api", backend[1] + "/api", "--token", TOKEN, "--connect-timeout", "0"])
    assert code == 2
    assert "404" in capsys.readouterr().err


def test_the_token_is_required(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("SWARMDECK_WORKER_TOKEN", raising=False)
    assert main(["--api", "http://127.0.0.1:9"]) == 2
    assert "no worker token" in capsys.readouterr().err


def test_the_command_trains_a_run_and_stops_on_sigterm(
    backend: tuple[FakeBackend, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    state, url = backend
    state.enqueue(FakeRun(1, TINY))
    monkeypatch.setenv("SWARMDECK_WORKER_TOKEN", TOKEN)
    agent = subprocess.Popen(
        [sys.executable, "-m", "workers", "--api", url, "--data", str(tmp_path), "--threads", "1"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until(lambda: 1 in state.finishes or agent.poll() is not None, what="the finish")
        assert state.finishes[1]["status"] == "succeeded"
        assert state.steps(1) == list(range(8))
        agent.send_signal(signal.SIGUSR1)  # the threads' stacks to stderr; it keeps running
        time.sleep(1)
        assert agent.poll() is None
    finally:
        agent.send_signal(signal.SIGTERM)
        _, err = agent.communicate(timeout=30)
    assert agent.returncode == 0, err
    assert "claimed run 1 attempt 1" in err
    assert "Thread 0x" in err  # faulthandler's dump names every thread
    assert 'workers/agent.py", line' in err  # ... with its frames: the claim loop's
