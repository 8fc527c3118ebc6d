"""Fixtures: a fresh database per test on SQLite and on the real PostgreSQL server, an app."""

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.settings import Settings
from tests.support import fresh_database

USER_TOKEN = "user-token-for-tests-" + "u" * 24
WORKER_TOKEN = "worker-token-for-tests-" + "w" * 24
TINY = {
    "episodes": 6,
    "n_envs": 2,
    "max_steps": 10,
    "warmup_transitions": 20,
    "batch_size": 8,
    "checkpoint_every": 3,
}


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty database: a new SQLite file, or a new schema on the PostgreSQL server."""
    with fresh_database(request.param, tmp_path, "t") as url:
        yield url


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    return Settings(
        data_dir=tmp_path / "data",
        database_url=database_url,
        user_token=USER_TOKEN,
        worker_token=WORKER_TOKEN,
        lease_s=30.0,
        sweep_interval_s=3600.0,
        max_body_bytes=200_000,
        max_checkpoint_bytes=1_000_000,
    )


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings), base_url="http://127.0.0.1:8000") as test_client:
        yield test_client


USER = {"Authorization": f"Bearer {USER_TOKEN}"}
WORKER = {"Authorization": f"Bearer {WORKER_TOKEN}"}
