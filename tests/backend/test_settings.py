"""Start-up refuses unsafe settings, naming the variable."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from backend.settings import Settings


@pytest.mark.parametrize(
    "token", ["replace-with-32+-random-characters-xxxxxxxx", "short", "CHANGE_ME" * 5]
)
def test_placeholder_or_short_tokens_are_refused(token: str) -> None:
    with pytest.raises(ValueError, match="SWARMDECK_ADMIN_TOKEN"):
        Settings(user_token=token)
    with pytest.raises(ValueError, match="SWARMDECK_WORKER_TOKEN"):
        Settings(worker_token=token)


def test_serve_exits_with_the_reason_on_a_placeholder(tmp_path: Path) -> None:
    env = {**os.environ, "SWARMDECK_ADMIN_TOKEN": "replace-with-32+-random-characters"}
    result = subprocess.run(
        [sys.executable, "-m", "backend", "--data-dir", str(tmp_path), "--workers", "0"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "SWARMDECK_ADMIN_TOKEN" in result.stderr
    assert not (tmp_path / "swarmdeck.db").exists()


def test_bad_numbers_in_the_environment_name_the_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SWARMDECK_LEASE_S", "soon")
    with pytest.raises(ValueError, match="SWARMDECK_LEASE_S"):
        Settings.from_env()
