"""The queue's state machine against a model, and the claims and migrations under contention."""

import shutil
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule
from sqlalchemy import select, text

from backend import queue
from backend.queue import ALLOWED, ConflictError, StaleAttemptError
from db import Database, upgrade
from db.models import MetricPoint, Run, RunEvent, RunStatus

S = RunStatus
LEASE = 10.0


def add_run(db: Database, limit: int = 3) -> int:
    with db.write() as session:
        run = queue.create_run(
            session,
            algo="maddpg",
            scenario="3a2o",
            seed=0,
            config={},
            resolved={},
            total_episodes=10,
            max_attempts=limit,
        )
        return run.id


class QueueMachine(RuleBasedStateMachine):
    """Random sequences of every queue operation on one run; a plain model says what the
    database must then hold, and every transition must be one of ALLOWED's."""

    def __init__(self) -> None:
        super().__init__()
        self.folder = Path(tempfile.mkdtemp(prefix="queue-machine-"))
        self.db = Database(f"sqlite:///{self.folder / 'queue.db'}")
        upgrade(self.db)
        self.run_id = add_run(self.db)
        self.status = S.queued
        self.attempt = 0
        self.limit = 3
        self.now = 1_000.0
        self.stored: set[int] = set()

    @rule()
    def claim(self) -> None:
        got = queue.claim(self.db, "w", LEASE, now=self.now)
        if self.status is S.queued:
            assert got is not None
            self.attempt += 1
            assert got.attempt == self.attempt
            self.status = S.running
            self.stored = {s for s in self.stored if s < (got.checkpoint_episode or 0)}
        else:
            assert got is None

    @rule(stale=st.booleans(), steps=st.lists(st.integers(0, 9), max_size=4))
    def report(self, stale: bool, steps: list[int]) -> None:
        attempt = self.attempt - 1 if stale else self.attempt
        points: list[tuple[int, dict[str, float | None]]] = [
            (s, {"reward": float(s)}) for s in steps
        ]
        if self.status is S.running and attempt == self.attempt and attempt >= 1:
            stored = queue.report(self.db, self.run_id, attempt, points, [], LEASE).count
            assert stored == len(set(steps) - self.stored)
            self.stored |= set(steps)
        else:
            with pytest.raises(StaleAttemptError):
                queue.report(self.db, self.run_id, attempt, points, [], LEASE)

    @rule(success=st.booleans(), retryable=st.booleans())
    def finish(self, success: bool, retryable: bool) -> None:
        status = S.succeeded if success else S.failed
        if self.status is not S.running:
            with pytest.raises(StaleAttemptError):
                queue.finish(self.db, self.run_id, max(self.attempt, 1), status, "x", retryable, {})
            return
        queue.finish(self.db, self.run_id, self.attempt, status, "x", retryable, {})
        if success:
            self.status = S.succeeded
        elif retryable and self.attempt < self.limit:
            self.status = S.queued
        else:
            self.status = S.failed

    @rule()
    def lease_expires(self) -> None:
        self.now += 2 * LEASE
        changed = queue.sweep(self.db, now=time.time() + 1e6)  # far past every lease
        if self.status is S.running:
            assert [r.id for r in changed] == [self.run_id]
            self.status = S.queued if self.attempt < self.limit else S.failed
        else:
            assert changed == []

    @rule()
    def cancel(self) -> None:
        if self.status in (S.succeeded, S.failed, S.cancelled):
            with pytest.raises(ConflictError):
                queue.cancel(self.db, self.run_id)
        else:
            queue.cancel(self.db, self.run_id)
            self.status = S.cancelled

    @rule()
    def retry(self) -> None:
        if self.status in (S.failed, S.cancelled):
            queue.retry(self.db, self.run_id, 3)
            self.status = S.queued
            self.limit = self.attempt + 3
        else:
            with pytest.raises(ConflictError):
                queue.retry(self.db, self.run_id, 3)

    @invariant()
    def database_matches_model(self) -> None:
        with self.db.read() as session:
            run = session.get(Run, self.run_id)
            assert run is not None
            assert run.status is self.status
            assert run.attempt == self.attempt
            if run.status is not S.running:
                assert run.lease_expires_at is None
            events = session.scalars(
                select(RunEvent).where(RunEvent.run_id == self.run_id).order_by(RunEvent.id)
            ).all()
            for event in events[1:]:
                assert S(event.to_status) in ALLOWED[S(event.from_status or "")]
            assert events[-1].to_status == self.status.value
            steps = session.scalars(
                select(MetricPoint.step).where(MetricPoint.run_id == self.run_id)
            ).all()
            assert sorted(steps) == sorted(self.stored)

    def teardown(self) -> None:
        self.db.dispose()
        shutil.rmtree(self.folder, ignore_errors=True)


TestQueueStateMachine = QueueMachine.TestCase
TestQueueStateMachine.settings = settings(
    max_examples=40,
    stateful_step_count=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def test_concurrent_claims_never_share_a_run(database_url: str) -> None:
    db = Database(database_url)
    upgrade(db)
    ids = [add_run(db) for _ in range(30)]
    claimed: list[int] = []
    lock = threading.Lock()
    errors: list[BaseException] = []

    def worker(name: str) -> None:
        try:
            while True:
                got = queue.claim(db, name, LEASE)
                if got is None:
                    return
                with lock:
                    claimed.append(got.id)
        except BaseException as error:  # surfaced below
            errors.append(error)

    threads = [threading.Thread(target=worker, args=(f"w{i}",)) for i in range(6)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    assert sorted(claimed) == sorted(ids)  # each exactly once
    db.dispose()


MIGRATE = """
import sys
import tempfile
from db import Database, upgrade
print(upgrade(Database(sys.argv[1])))
"""


def test_two_servers_starting_at_once_migrate_once(database_url: str) -> None:
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", MIGRATE, database_url],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(3)
    ]
    outputs = [p.communicate(timeout=120) for p in processes]
    assert [p.returncode for p in processes] == [0, 0, 0], outputs
    assert sorted(out.strip() for out, _ in outputs) == ["False", "False", "True"]
    db = Database(database_url)
    with db.read() as session:
        versions = session.execute(text("SELECT version_num FROM alembic_version")).all()
    assert len(versions) == 1
    db.dispose()


def test_a_new_file_turns_to_wal_after_another_writer_lets_go(tmp_path: Path) -> None:
    # A new file is in rollback mode, and while another connection writes, SQLite refuses the
    # switch to WAL at once, without waiting (CI met it with three servers on one new file).
    path = tmp_path / "t.db"
    writer = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    writer.execute("CREATE TABLE t (a INTEGER)")
    writer.execute("BEGIN IMMEDIATE")
    writer.execute("INSERT INTO t VALUES (1)")
    release = threading.Timer(0.3, lambda: writer.execute("COMMIT"))
    release.start()
    db = Database(f"sqlite:///{path}")
    try:
        with db.read() as session:
            assert session.execute(text("PRAGMA journal_mode")).scalar() == "wal"
            assert session.execute(text("SELECT count(*) FROM t")).scalar() == 1
    finally:
        release.join()
        db.dispose()
        writer.close()


def test_migrations_build_exactly_the_models(database_url: str) -> None:
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    from db.models import Base

    db = Database(database_url)
    upgrade(db)
    with db.engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    assert differences == []
    db.dispose()


def test_a_restart_gives_running_runs_a_fresh_lease(database_url: str) -> None:
    db = Database(database_url)
    upgrade(db)
    run_id = add_run(db)
    queue.claim(db, "w", LEASE, now=time.time() - 10 * LEASE)  # its lease ran out long ago
    assert queue.extend_leases(db, LEASE) == 1
    assert queue.sweep(db) == []  # the sweeper leaves it to its (alive, retrying) worker
    with db.read() as session:
        run = session.get(Run, run_id)
        assert run is not None
        assert run.status is S.running
        assert run.lease_expires_at is not None
        assert run.lease_expires_at > time.time()
    db.dispose()
