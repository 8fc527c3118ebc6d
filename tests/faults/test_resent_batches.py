"""A batch re-sent after its acknowledgement was lost (a timeout, a dropped connection) is
harmless: it is stored once, and live viewers are not sent its points a second time."""

import time

import httpx
import pytest

from tests.faults.cluster import WORKER
from tests.faults.conftest import MakeCluster

pytestmark = [pytest.mark.timeout(60)]


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_resent_batch_is_stored_once_and_pushed_once(make_cluster: MakeCluster) -> None:
    cluster = make_cluster(lease_s=30)
    backend = cluster.backend
    run_id = backend.create_run({"episodes": 100})
    viewer = cluster.watch(run_id)
    http = httpx.Client(base_url=backend.url, headers=WORKER, timeout=10)
    claimed = http.post("/api/worker/claim", json={"worker_id": "w1"}).json()["run"]
    assert claimed["id"] == run_id
    batch = {
        "attempt": claimed["attempt"],
        "points": [{"step": s, "values": {"reward": float(s)}} for s in range(10)],
    }
    first = http.post(f"/api/worker/runs/{run_id}/report", json=batch)
    again = http.post(f"/api/worker/runs/{run_id}/report", json=batch)  # the ack was lost
    assert (first.json()["stored"], again.json()["stored"]) == (10, 0)
    assert backend.metrics(run_id)["reward"]["step"] == list(range(10))
    time.sleep(1.0)  # let the live stream deliver
    steps = [
        point["step"]
        for message in viewer.received()
        if message["type"] == "points"
        for point in message["points"]
    ]
    assert steps == list(range(10))
