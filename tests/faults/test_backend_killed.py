"""SIGKILL the backend while workers report, then start it again on the same port and database:
the batches the workers buffered meanwhile arrive, no point is lost and none is stored twice,
and the SQLite file the kill left behind passes ``PRAGMA integrity_check``."""

import threading
import time

import httpx
import pytest

from db.models import RunStatus
from tests.faults.cluster import (
    TINY,
    WORKER,
    Backend,
    Cluster,
    assert_every_step_once,
    claims,
    wait_until,
)
from tests.faults.conftest import MakeCluster

pytestmark = [pytest.mark.slow, pytest.mark.timeout(150)]

EPISODES = 80
SERIES = ("reward", "tec", "conflicts", "captures", "efficiency")


class Ingester(threading.Thread):
    """A second worker, over plain HTTP: batches of 500 points x 5 series, each sent as soon as
    the one before is acknowledged and re-sent until it is (so the kill lands mid-request)."""

    def __init__(self, backend: Backend, run_id: int, attempt: int) -> None:
        super().__init__(daemon=True)
        self.http = httpx.Client(base_url=backend.url, headers=WORKER, timeout=10)
        self.run_id, self.attempt = run_id, attempt
        self.steps_sent = 0
        self.stored = 0
        self.retries = 0
        self.acknowledged = 0
        self.stop = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._send_until_stopped()
        except BaseException as error:  # reported by the test, not lost with the thread
            self.error = error

    def _send_until_stopped(self) -> None:
        while not self.stop.is_set():
            steps = range(self.steps_sent, self.steps_sent + 500)
            body = {
                "attempt": self.attempt,
                "points": [{"step": s, "values": {n: s * 0.5 for n in SERIES}} for s in steps],
            }
            while True:
                try:
                    answer = self.http.post(f"/api/worker/runs/{self.run_id}/report", json=body)
                except httpx.TransportError:
                    answer = None
                if answer is not None and answer.status_code == 200:
                    break
                assert answer is None or answer.status_code >= 500, answer.text
                self.retries += 1
                time.sleep(0.05)
            self.stored += answer.json()["stored"]
            self.steps_sent += 500
            self.acknowledged += 1


def claim_for(backend: Backend, worker_id: str) -> tuple[int, int]:
    answer = httpx.post(
        f"{backend.url}/api/worker/claim", json={"worker_id": worker_id}, headers=WORKER
    )
    run = answer.json()["run"]
    return run["id"], run["attempt"]


def restart(cluster: Cluster, down_s: float) -> None:
    cluster.backend.kill()
    if cluster.database_url.startswith("sqlite"):
        assert cluster.sqlite_integrity() == ["ok"]  # the file exactly as the kill left it
    time.sleep(down_s)  # the workers buffer meanwhile
    cluster.backend.start()


def test_killed_backend_restarts_and_buffered_batches_arrive(make_cluster: MakeCluster) -> None:
    cluster = make_cluster(lease_s=30)  # longer than the outage: the attempts survive it
    backend = cluster.backend
    ingest_run = backend.create_run({**TINY, "episodes": 20_000})
    ingester = Ingester(backend, *claim_for(backend, "ingester"))
    assert ingester.run_id == ingest_run
    run_id = backend.create_run({**TINY, "episodes": EPISODES})
    worker = cluster.start_worker("w1")
    cluster.wait_run(run_id, lambda r: r["episodes_done"] >= 20, "reporting", timeout=60)
    ingester.start()
    wait_until(lambda: ingester.acknowledged >= 2, "the ingester's batches are acknowledged")

    restart(cluster, down_s=1.5)
    acknowledged = ingester.acknowledged
    run = cluster.wait_run(
        run_id, lambda r: r["status"] in ("succeeded", "failed"), "finished", timeout=90
    )
    assert run["status"] == "succeeded", run["reason"]
    assert [e["attempt"] for e in claims(run)] == [1]  # one attempt: nothing was re-queued
    assert "failed (try 1)" in worker.log()  # the worker did buffer through the outage
    assert run["summary"]["episodes_reported"] == EPISODES
    assert_every_step_once(cluster, run_id, EPISODES)

    wait_until(lambda: ingester.acknowledged >= acknowledged + 2, "ingestion resumes")
    ingester.stop.set()
    ingester.join(30)
    assert ingester.error is None
    sent = ingester.steps_sent
    assert ingester.retries >= 1
    # The batch in flight at the kill may have been committed without its answer: re-sent,
    # it stores nothing, and no answer counts it. Every other batch was counted once.
    unanswered = sent * len(SERIES) - ingester.stored
    assert unanswered in (0, 500 * len(SERIES))
    assert cluster.stored_points(ingest_run) == {n: (sent, sent, 0, sent - 1) for n in SERIES}
    if cluster.database_url.startswith("sqlite"):
        assert cluster.sqlite_integrity() == ["ok"]


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_outage_longer_than_the_lease_loses_no_point(make_cluster: MakeCluster) -> None:
    """The sweeper of the restarted backend may re-queue a run whose lease ran out while it
    was down; the run then resumes from its checkpoint and still stores every step once."""
    cluster = make_cluster(lease_s=3, sweep_interval_s=0.1)  # sweeps before a heartbeat
    cluster.start_worker("w1")
    run_id = cluster.backend.create_run({**TINY, "episodes": EPISODES})
    cluster.wait_run(run_id, lambda r: (r["checkpoint_episode"] or 0) >= 20, "checkpointed")
    restart(cluster, down_s=4.0)
    run = cluster.wait_run(
        run_id, lambda r: r["status"] in ("succeeded", "failed"), "finished", timeout=90
    )
    assert run["status"] == "succeeded", run["reason"]
    assert_every_step_once(cluster, run_id, EPISODES)
    assert cluster.runs_in(RunStatus.running) == []
