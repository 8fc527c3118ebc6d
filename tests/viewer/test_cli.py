"""``swarmdeck view``'s refusals: each says what is wrong and exits non-zero."""

import os
import subprocess
import sys

import pytest

from backend.viewer.cli import LocalViserServer, main, parse_args
from tests.support import free_port
from tests.viewer.conftest import ADMIN_TOKEN, ROOT, WORKER_TOKEN, Backend

pytestmark = pytest.mark.timeout(120)


def test_it_binds_to_loopback_by_default() -> None:
    args = parse_args(["--run", "3"])
    assert (args.host, args.port, args.api) == ("127.0.0.1", 8080, "http://127.0.0.1:8000")


def test_an_unknown_run_is_refused_by_the_real_command(backend: Backend) -> None:
    env = {k: v for k, v in os.environ.items() if k != "SWARMDECK_TOKEN"}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "backend.viewer",
            "--run",
            "999",
            "--api",
            backend.url,
            "--token",
            ADMIN_TOKEN,
            "--port",
            "0",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1
    assert "run 999 does not exist" in done.stderr
    assert "Traceback" not in done.stderr


def test_a_bad_token_is_refused(backend: Backend, capsys: pytest.CaptureFixture[str]) -> None:
    run = backend.create_run()
    assert main(["--run", str(run["id"]), "--api", backend.url, "--token", "wrong"]) == 1
    error = capsys.readouterr().err
    assert "refused the token (401" in error
    assert "--token or SWARMDECK_TOKEN" in error


def test_the_worker_token_is_refused(backend: Backend, capsys: pytest.CaptureFixture[str]) -> None:
    run = backend.create_run()
    assert main(["--run", str(run["id"]), "--api", backend.url, "--token", WORKER_TOKEN]) == 1
    assert "may not read runs (403" in capsys.readouterr().err


def test_no_token_is_refused(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("SWARMDECK_TOKEN", raising=False)
    assert main(["--run", "1"]) == 2
    assert "no token" in capsys.readouterr().err


def test_an_unreachable_server_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    url = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    assert main(["--run", "1", "--api", url, "--token", "t"]) == 1
    error = capsys.readouterr().err
    assert f"cannot reach the swarmdeck API at {url}" in error


def test_a_url_that_is_not_http_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--run", "1", "--api", "ftp://x", "--token", "t"]) == 2
    assert "expected an http(s) URL" in capsys.readouterr().err


def test_an_address_it_cannot_listen_on_is_refused(
    backend: Backend, capsys: pytest.CaptureFixture[str]
) -> None:
    run = backend.create_run()
    argv = ["--run", str(run["id"]), "--api", backend.url, "--token", ADMIN_TOKEN]
    assert main([*argv, "--host", "no-such-host.invalid"]) == 2
    assert "--host no-such-host.invalid: cannot listen there" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--run", "0"], ["--run", "1", "--port", "70000"], []])
def test_bad_arguments_are_usage_errors(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        parse_args(argv)
    assert exit_.value.code == 2


def test_the_viewer_never_opens_a_public_share_tunnel(capsys: pytest.CaptureFixture[str]) -> None:
    server = LocalViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        assert server.request_share_url() is None
        assert server._share_tunnel is None  # viser's tunnel was never created
    finally:
        server.stop()
    assert "refused a request to share" in capsys.readouterr().err
