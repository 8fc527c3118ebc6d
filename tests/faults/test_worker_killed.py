"""SIGKILL a worker that holds runs: after the lease each run is re-queued and resumed from its
last checkpoint by another worker, or failed with its reason once out of attempts. Nothing
stays running and no metric step is stored twice."""

import signal

import pytest

from db.models import RunStatus
from tests.faults.cluster import (
    TINY,
    alive,
    assert_every_step_once,
    claims,
    resumed_at,
    wait_until,
)
from tests.faults.conftest import MakeCluster

pytestmark = [pytest.mark.slow, pytest.mark.timeout(150)]

EPISODES = 60


@pytest.mark.parametrize(
    "database_url", ["sqlite"], indirect=True
)  # PostgreSQL: test_worker_stopped
def test_killed_worker_runs_are_requeued_and_resumed_elsewhere(make_cluster: MakeCluster) -> None:
    cluster = make_cluster(lease_s=4, max_attempts=3)
    first = cluster.start_worker("w1", slots=2)
    run_ids = [cluster.backend.create_run({**TINY, "episodes": EPISODES}, seed=s) for s in (0, 1)]
    viewers = {run_id: cluster.watch(run_id) for run_id in run_ids}
    for run_id in run_ids:
        cluster.wait_run(
            run_id, lambda r: (r["checkpoint_episode"] or 0) >= 10, "checkpointed", timeout=90
        )
    trainers = first.trainers()
    assert len(trainers) == 2
    first.signal(signal.SIGKILL)
    first.process.wait(10)
    # Orphaned, each training process stops at its next event (its stdout pipe is broken).
    wait_until(lambda: not any(alive(pid) for pid in trainers), "the orphans exit", 20)

    for run_id in run_ids:
        cluster.wait_run(run_id, lambda r: r["status"] == "queued", "re-queued", timeout=20)
    second = cluster.start_worker("w2", slots=2)
    for run_id in run_ids:
        run = cluster.wait_run(
            run_id, lambda r: r["status"] in ("succeeded", "failed"), "finished", timeout=90
        )
        assert run["status"] == "succeeded", run["reason"]
        assert [e["reason"] for e in claims(run)] == [
            "claimed by worker w1",
            "claimed by worker w2",
        ]
        requeued = [e for e in run["events"] if e["to_status"] == "queued" and e["attempt"] == 1]
        assert [e["reason"] for e in requeued] == [
            "lease of worker w1 expired at attempt 1; re-queued"
        ]
        checkpoint, first_step = resumed_at(viewers[run_id], 2)
        assert checkpoint is not None
        assert checkpoint >= 10
        assert first_step == checkpoint
        assert_every_step_once(cluster, run_id, EPISODES)
    assert cluster.runs_in(RunStatus.running) == []
    assert second.process.poll() is None


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_killed_worker_run_fails_with_its_reason_after_the_last_attempt(
    make_cluster: MakeCluster,
) -> None:
    cluster = make_cluster(lease_s=3, max_attempts=1)
    worker = cluster.start_worker("w1")
    run_id = cluster.backend.create_run({**TINY, "episodes": 100_000})
    cluster.wait_run(run_id, lambda r: r["episodes_done"] >= 10, "reporting")
    worker.signal(signal.SIGKILL)

    run = cluster.wait_run(run_id, lambda r: r["status"] == "failed", "failed", timeout=20)
    assert run["reason"] == "lease of worker w1 expired at attempt 1, the last of 1"
    assert [e["to_status"] for e in run["events"]] == ["queued", "running", "failed"]
    assert run["worker_id"] is None
    assert cluster.runs_in(RunStatus.running) == []
    stored = cluster.stored_points(run_id)
    assert stored
    assert all(rows == distinct for rows, distinct, _, _ in stored.values())
