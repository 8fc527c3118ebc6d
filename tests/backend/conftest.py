"""Fixtures: a fresh database per test on SQLite and on the real PostgreSQL server, an app."""

import secrets
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.settings import Settings

POSTGRES = "postgresql://postgres@127.0.0.1:5432/test"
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
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'test.db'}"
        return
    schema = "t_" + secrets.token_hex(6)
    with psycopg.connect(POSTGRES, autocommit=True) as connection:
        connection.execute(f"CREATE SCHEMA {schema}")
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/test?options=-csearch_path%3D{schema}"
    finally:
        with psycopg.connect(POSTGRES, autocommit=True) as connection:
            connection.execute(f"DROP SCHEMA {schema} CASCADE")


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
