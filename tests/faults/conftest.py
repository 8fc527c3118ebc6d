"""Fixtures of the fault tests: a fresh database (SQLite file or PostgreSQL schema) and a
factory of clusters (backend + workers as separate processes) that are killed at the end."""

import secrets
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import psycopg
import pytest

from tests.faults.cluster import Cluster

MakeCluster = Callable[..., Cluster]

#: The PostgreSQL server of this machine (tests/backend/conftest.py uses the same).
POSTGRES = "postgresql://postgres@127.0.0.1:5432/test"


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty database, as in tests/backend/conftest.py: a new SQLite file, or a new schema
    on the PostgreSQL server (a test limits itself to SQLite with
    ``@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)``)."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'faults.db'}"
        return
    schema = "f_" + secrets.token_hex(6)
    with psycopg.connect(POSTGRES, autocommit=True) as connection:
        connection.execute(f"CREATE SCHEMA {schema}")
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/test?options=-csearch_path%3D{schema}"
    finally:
        with psycopg.connect(POSTGRES, autocommit=True) as connection:
            connection.execute(f"DROP SCHEMA {schema} CASCADE")


@pytest.fixture
def make_cluster(database_url: str, tmp_path: Path) -> Iterator[MakeCluster]:
    """``make_cluster(lease_s=..., max_attempts=...)``: a started backend on the test's
    database; the test starts its workers. Every process is killed when the test ends."""
    made: list[Cluster] = []

    def make(**settings: Any) -> Cluster:
        cluster = Cluster(tmp_path / f"cluster-{len(made)}", database_url, **settings)
        cluster.folder.mkdir()
        made.append(cluster)
        cluster.backend.start()
        return cluster

    try:
        yield make
    finally:
        for cluster in made:
            cluster.close()
