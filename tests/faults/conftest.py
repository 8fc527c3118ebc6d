"""Fixtures of the fault tests: a fresh database (SQLite file or PostgreSQL schema) and a
factory of clusters (backend + workers as separate processes) that are killed at the end."""

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.faults.cluster import Cluster
from tests.support import fresh_database

MakeCluster = Callable[..., Cluster]

#: The PostgreSQL server of this machine (tests/backend/conftest.py uses the same).


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty database, as in tests/backend/conftest.py: a new SQLite file, or a new schema
    on the PostgreSQL server (a test limits itself to SQLite with
    ``@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)``)."""
    with fresh_database(request.param, tmp_path, "f") as url:
        yield url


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
