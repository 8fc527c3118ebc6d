"""SIGSTOP a worker past its lease: the sweeper hands its run to another worker; after SIGCONT
the stale attempt's writes are refused (409) and the resumed worker kills its training, while
the new attempt's points are the ones kept."""

import signal

import httpx
import pytest

from db.models import RunStatus
from tests.faults.cluster import (
    SPARSE,
    WORKER,
    alive,
    assert_every_step_once,
    assert_resume_was_exact,
    claims,
    pushed_by,
    resumed_at,
    wait_until,
)
from tests.faults.conftest import MakeCluster

pytestmark = [pytest.mark.slow, pytest.mark.timeout(150)]

EPISODES = 80


def test_stopped_worker_is_refused_after_its_lease_and_the_new_attempt_kept(
    make_cluster: MakeCluster,
) -> None:
    cluster = make_cluster(lease_s=4, max_attempts=3)
    stopped = cluster.start_worker("w1")
    run_id = cluster.backend.create_run({**SPARSE, "episodes": EPISODES})
    viewer = cluster.watch(run_id)
    cluster.wait_run(
        run_id,
        lambda r: (
            (r["checkpoint_episode"] or 0) >= 20
            and r["episodes_done"] >= r["checkpoint_episode"] + 4
        ),
        "checkpointed, and reporting past it",
    )
    first_trainer = stopped.trainer_of(run_id, 1)
    assert first_trainer is not None
    stopped.signal(signal.SIGSTOP)

    cluster.wait_run(run_id, lambda r: r["status"] == "queued", "re-queued", timeout=20)
    cluster.start_worker("w2")
    resumed = cluster.wait_run(
        run_id, lambda r: r["attempt"] == 2 and r["status"] == "running", "claimed again"
    )
    checkpoint = resumed["checkpoint_episode"]
    cluster.wait_run(
        run_id, lambda r: r["episodes_done"] >= checkpoint + 10, "reporting at attempt 2"
    )
    stopped.signal(signal.SIGCONT)
    # Its next heartbeat or report answers 409, and it kills its training at once.
    wait_until(lambda: not alive(first_trainer), "the stale attempt's training is killed", 20)
    stale = httpx.post(
        f"{cluster.backend.url}/api/worker/runs/{run_id}/report",
        json={"attempt": 1, "points": [{"step": 0, "values": {"reward": 1.0}}]},
        headers=WORKER,
    )
    assert stale.status_code == 409, stale.text

    run = cluster.wait_run(
        run_id, lambda r: r["status"] in ("succeeded", "failed"), "finished", timeout=90
    )
    assert run["status"] == "succeeded", run["reason"]
    assert run["attempt"] == 2
    assert [e["reason"] for e in claims(run)] == ["claimed by worker w1", "claimed by worker w2"]
    assert run["summary"]["worker_id"] == "w2"
    assert "refused (409)" in stopped.log()
    assert stopped.process.poll() is None  # the stopped worker lives on
    claimed_at, first_step = resumed_at(viewer, 2)
    assert claimed_at == checkpoint
    assert first_step == checkpoint
    assert_every_step_once(cluster, run_id, EPISODES)
    # From the checkpoint on, every stored value is the one attempt 2 sent (wall_s alone
    # tells the attempts apart): nothing of the stale attempt was kept.
    pushed = pushed_by(viewer.received(), 2)
    assert set(pushed) == set(range(checkpoint, EPISODES))
    for name, series in cluster.backend.metrics(run_id).items():
        kept = dict(zip(series["step"], series["value"], strict=True))
        assert {s: kept[s] for s in pushed} == {s: v[name] for s, v in pushed.items()}, name
    assert_resume_was_exact(cluster, run_id, pushed_by(viewer.received(), 1), checkpoint)
    assert cluster.runs_in(RunStatus.running) == []
