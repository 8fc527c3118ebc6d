"""SIGKILL a run's training subprocess: the worker reports it, the run is re-queued (or failed on
its last attempt), and the worker itself lives on and takes the next run."""

import os
import signal

import pytest

from db.models import RunStatus
from tests.faults.cluster import (
    SPARSE,
    TINY,
    Cluster,
    Worker,
    assert_every_step_once,
    assert_resume_was_exact,
    claims,
    pushed_by,
    resumed_at,
)
from tests.faults.conftest import MakeCluster

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]

EPISODES = 60


def kill_training_after_a_checkpoint(cluster: Cluster, worker: Worker, run_id: int) -> int:
    cluster.wait_run(
        run_id,
        lambda r: (
            (r["checkpoint_episode"] or 0) >= 20
            and r["episodes_done"] >= r["checkpoint_episode"] + 4
        ),
        "checkpointed, and reporting past it",
    )
    trainer = worker.trainer_of(run_id, 1)
    assert trainer is not None, "no training subprocess of attempt 1"
    os.kill(trainer, signal.SIGKILL)
    return trainer


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_killed_training_is_requeued_and_resumed_by_the_same_worker(
    make_cluster: MakeCluster,
) -> None:
    cluster = make_cluster(lease_s=5, max_attempts=3)
    worker = cluster.start_worker("w1")
    run_id = cluster.backend.create_run({**SPARSE, "episodes": EPISODES})
    viewer = cluster.watch(run_id)
    kill_training_after_a_checkpoint(cluster, worker, run_id)

    run = cluster.wait_run(run_id, lambda r: r["status"] in ("succeeded", "failed"), "finished")
    assert run["status"] == "succeeded", run["reason"]
    assert run["attempt"] == 2
    requeued = [e for e in run["events"] if e["to_status"] == "queued" and e["attempt"] == 1]
    assert len(requeued) == 1
    assert requeued[0]["reason"].startswith(
        "attempt 1 failed (training process killed by SIGKILL"
    ), requeued[0]["reason"]
    assert [e["reason"] for e in claims(run)] == ["claimed by worker w1"] * 2
    assert worker.process.poll() is None, "the worker died with its training"
    assert run["summary"]["worker_id"] == "w1"
    checkpoint, first_step = resumed_at(viewer, 2)
    assert checkpoint is not None
    assert checkpoint >= 20
    assert first_step == checkpoint  # resumed from the checkpoint, not from scratch
    assert_every_step_once(cluster, run_id, EPISODES)
    assert_resume_was_exact(cluster, run_id, pushed_by(viewer.received(), 1), checkpoint)
    assert run["episodes_done"] == EPISODES == run["checkpoint_episode"]


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_killed_training_on_the_last_attempt_fails_with_the_reason(
    make_cluster: MakeCluster,
) -> None:
    cluster = make_cluster(lease_s=5, max_attempts=1)
    worker = cluster.start_worker("w1")
    run_id = cluster.backend.create_run({**SPARSE, "episodes": EPISODES})
    kill_training_after_a_checkpoint(cluster, worker, run_id)

    run = cluster.wait_run(run_id, lambda r: r["status"] in ("succeeded", "failed"), "finished")
    assert run["status"] == "failed"
    assert run["reason"].startswith("training process killed by SIGKILL"), run["reason"]
    assert run["reason"].endswith("after 1 attempts"), run["reason"]
    assert run["events"][-1]["to_status"] == "failed"
    assert run["events"][-1]["reason"] == run["reason"]
    assert run["attempt"] == 1

    # The worker lives on and takes the next run.
    next_id = cluster.backend.create_run({**TINY, "episodes": 6})
    following = cluster.wait_run(
        next_id, lambda r: r["status"] in ("succeeded", "failed"), "finished"
    )
    assert following["status"] == "succeeded", following["reason"]
    assert following["summary"]["worker_id"] == "w1"
    assert worker.process.poll() is None
    assert cluster.runs_in(RunStatus.running) == []
